"""DD-PPO: the PPO trainer on several processes (Wijmans et al.; REFERENCE.md "RL finetuning").

Launch the usual command under torchrun (docs/distributed.md), e.g.

    torchrun --nproc_per_node 2 -m pirlnav.cli finetune --from BC.pt --steps 200000

Each worker runs its own envs (episode order seeded by rank) and its own copy of the policy,
which starts equal to rank 0's. After every backward pass the gradients are averaged with one
all-reduce, each worker's weighted by the steps it collected (a preempted worker counts
proportionally less), so the copies stay identical and the update is the gradient of the mean
loss over every collected step. Metrics are summed over workers; only rank 0 logs and writes
checkpoints, which hold every rank's own envs and RNGs (`PPOTrainer.state_dict`).

Backend: `backend_for(device)`: gloo on the CPU; on CUDA NCCL for the GPU tensors (gradients,
weights) with gloo beside it for the CPU ones (metrics, checkpoint gathers). With device
`auto` or `cuda` each rank uses cuda:LOCAL_RANK.

Preemption: a worker stops collecting once it has done at least 25% of its rollout and at least
`workers_needed(sync_frac, world_size)` workers have finished theirs (a shared counter in a TCP
store, one key per update), so one slow worker does not stall the rest.
"""

from __future__ import annotations

import os
import time

import torch
import torch.distributed as dist

from pirlnav.devices import resolve_device

MIN_ROLLOUT_FRACTION = 0.25


def workers_needed(sync_frac: float, world_size: int) -> int:
    """Finished workers that preempt the rest: int(sync_frac * world_size), at least 1
    (habitat's rule; `>= sync_frac * world_size` would need both of 2 workers at 0.6, so the
    last one could never be cut short)."""
    return max(1, int(sync_frac * world_size))


def local_device(spec: str, local_rank: int) -> torch.device:
    """The device of a worker with this `local_rank`: `auto` (when CUDA is present) and `cuda`
    mean cuda:LOCAL_RANK; `cpu` and `cuda:N` are taken as given. DeviceError (one line) for
    CUDA where there is none, or a local rank past the last GPU."""
    text = str(spec).strip().lower()
    if text == "cuda" or (text == "auto" and torch.cuda.is_available()):
        return resolve_device(f"cuda:{local_rank}")
    return resolve_device(spec)


def backend_for(device: torch.device) -> str:
    """The process-group backend for tensors on `device`: NCCL for CUDA ones, with gloo for
    the CPU-side collectives; gloo alone on the CPU."""
    return "cpu:gloo,cuda:nccl" if device.type == "cuda" else "gloo"


class Workers:
    """The data-parallel layer over an initialised torch.distributed process group.

    `store` holds the preemption counters (default: a TCP store beside torchrun's). Tests that
    need a slow or blocked worker subclass this and override `preempt` / `finish_rollout`.
    """

    def __init__(self, sync_frac: float = 0.6, store: dist.Store | None = None):
        self.rank, self.world_size = dist.get_rank(), dist.get_world_size()
        self.local_rank = int(os.environ.get("LOCAL_RANK", self.rank))
        self.is_main = self.rank == 0
        self.sync_frac = sync_frac
        self.needed = workers_needed(sync_frac, self.world_size)
        self.store = store if store is not None else _default_store()
        self.preempted = 0  # rollouts this worker cut short
        self._update = 0

    def device_for(self, spec: str) -> torch.device:
        """This worker's device for `spec` (see `local_device`); selects it on CUDA."""
        device = local_device(spec, self.local_rank)
        if device.type == "cuda":
            torch.cuda.set_device(device)
        return device

    def broadcast_module(self, module: torch.nn.Module) -> None:
        """Copy rank 0's parameters and buffers to every worker."""
        for t in list(module.parameters()) + list(module.buffers()):
            dist.broadcast(t.data, 0)

    def all_reduce_grads(self, params: list[torch.nn.Parameter], weight: float) -> None:
        """Replace the gradients of `params` by their average over workers weighted by each
        worker's `weight` (its steps in the minibatch): sum(w_i g_i) / sum(w_i), in one flat
        all-reduce whose last element carries the weights' sum."""
        grads = [p.grad for p in params if p.grad is not None]
        if not grads:
            return
        one = torch.ones(1, dtype=grads[0].dtype, device=grads[0].device)
        flat = torch.cat([g.reshape(-1) for g in grads] + [one]) * weight
        dist.all_reduce(flat)
        flat = flat[:-1] / flat[-1]
        offset = 0
        for g in grads:
            g.copy_(flat[offset : offset + g.numel()].view_as(g))
            offset += g.numel()

    def sum(self, values: dict[str, float]) -> dict[str, float]:
        """Sums over workers, key by key (every worker passes the same keys)."""
        keys = sorted(values)
        t = torch.tensor([float(values[k]) for k in keys], dtype=torch.float64)
        dist.all_reduce(t)
        return dict(zip(keys, t.tolist(), strict=True))

    def gather(self, obj) -> list | None:
        """Every worker's `obj` (picklable, CPU tensors), by rank, on rank 0; None elsewhere."""
        out = [None] * self.world_size if self.is_main else None
        dist.gather_object(obj, out, dst=0)
        return out

    def start_rollout(self, update: int) -> None:
        """Remember which update's counter to read."""
        self._update = update

    def finished(self) -> int:
        """Workers that have finished this update's rollout so far."""
        return self.store.add(f"rollout_done_{self._update}", 0)

    def preempt(self, t: int, t_len: int) -> bool:
        """The preemption rule: >= 25% of the rollout done and >= `needed` workers finished."""
        if t < MIN_ROLLOUT_FRACTION * t_len:
            return False
        stop = self.finished() >= self.needed
        self.preempted += int(stop)
        return stop

    def finish_rollout(self, update: int) -> None:
        """Count this worker as finished with the rollout of `update`."""
        self.store.add(f"rollout_done_{update}", 1)


def _default_store() -> dist.Store:
    """A TCP store beside the process group's (torchrun's MASTER_ADDR, MASTER_PORT + 1)."""
    host = os.environ.get("MASTER_ADDR", "127.0.0.1")
    port = int(os.environ.get("MASTER_PORT", "29500")) + 1
    return dist.TCPStore(host, port, dist.get_world_size(), dist.get_rank() == 0)


def share_cores(local_workers: int) -> None:
    """Give each of `local_workers` processes on this machine its share of the cores, for
    torch and for the numba renderer (oversubscribed threads spin: 2 workers on 2 cores ran 5x
    slower than one before this)."""
    import numba

    n = max(1, (os.cpu_count() or 1) // local_workers)
    torch.set_num_threads(n)
    numba.set_num_threads(min(n, numba.config.NUMBA_NUM_THREADS))


def init_from_env(sync_frac: float = 0.6, device: str = "auto"):
    """Workers for a torchrun launch (WORLD_SIZE > 1 in the environment), else None; the
    process group's backend follows this rank's `device` (`backend_for`)."""
    if int(os.environ.get("WORLD_SIZE", "1")) <= 1:
        return None
    share_cores(int(os.environ.get("LOCAL_WORLD_SIZE", os.environ["WORLD_SIZE"])))
    if not dist.is_initialized():
        local = local_device(device, int(os.environ.get("LOCAL_RANK", "0")))
        dist.init_process_group(backend_for(local))
    return Workers(sync_frac)


def _free_port() -> int:
    """A TCP port free now on this machine (the next one up is the preemption store's)."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _entry(rank: int, world_size: int, port: int, fn, args: tuple) -> None:
    os.environ.update(
        MASTER_ADDR="127.0.0.1",
        MASTER_PORT=str(port),
        RANK=str(rank),
        WORLD_SIZE=str(world_size),
        LOCAL_RANK=str(rank),
        LOCAL_WORLD_SIZE=str(world_size),
    )
    share_cores(world_size)
    dist.init_process_group(
        "gloo", init_method=f"tcp://127.0.0.1:{port}", rank=rank, world_size=world_size
    )
    try:
        fn(rank, *args)
    finally:
        dist.destroy_process_group()


def spawn_local(world_size: int, fn, *args) -> None:
    """Run `fn(rank, *args)` in `world_size` local processes joined in a gloo group (tests and
    benchmarks; real runs use torchrun). `fn` must be importable (a module-level function)."""
    import torch.multiprocessing as mp

    mp.spawn(_entry, args=(world_size, _free_port(), fn, args), nprocs=world_size, join=True)


def train_worker(rank: int, spec: dict) -> None:
    """One DD-PPO worker for `spawn_local`: train `spec["updates"]` updates and save this
    rank's final weights, metrics and preemption count to spec["out"]/rank-R.pt.

    spec: cfg (PPOConfig fields), episodes (folder), houses (cache folder), init (checkpoint
    path or None), updates, out, and optionally workers_class (a `Workers` subclass, importable
    by name, e.g. a test's blocked worker).
    """
    from pathlib import Path

    from pirlnav.layout import load_checkpoint, save_atomic
    from pirlnav.learn.configs import PPOConfig
    from pirlnav.learn.ppo import PPOTrainer
    from pirlnav.task.dataset import read_dataset
    from pirlnav.task.env import load_houses

    cfg = PPOConfig(**spec["cfg"])
    dataset = read_dataset(spec["episodes"])
    houses = load_houses(dataset, spec["houses"])
    init = load_checkpoint(spec["init"]) if spec.get("init") else None
    workers = spec.get("workers_class", Workers)(cfg.sync_frac)
    trainer = PPOTrainer(cfg, dataset, houses, init, None, workers)
    metrics, t0 = [], time.perf_counter()
    for _ in range(spec["updates"]):
        metrics.append(trainer.train_update())
    seconds = time.perf_counter() - t0
    flat = torch.cat([p.detach().flatten() for p in trainer.policy.parameters()])
    save_atomic(
        {
            "params": flat,
            "metrics": metrics,
            "preempted": workers.preempted,
            "steps": trainer.steps,
            "seconds": seconds,
        },
        Path(spec["out"]) / f"rank-{rank}.pt",
    )
