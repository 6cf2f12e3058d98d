"""DD-PPO: the PPO trainer on several processes (Wijmans et al.; REFERENCE.md "RL finetuning").

Launch the usual command under torchrun, e.g.

    torchrun --nproc_per_node 2 -m pirlnav.cli finetune --from BC.pt --steps 200000

Each worker runs its own envs (episode order seeded by rank) and its own copy of the policy,
which starts equal to rank 0's; after every backward pass the gradients are averaged with one
all-reduce, so the copies stay identical. Metrics are summed over workers; only rank 0 logs and
writes checkpoints. Backend: gloo (the trainer keeps its tensors on the CPU; NCCL needs them on
the GPU, which the trainer does not do yet).

Preemption: a worker stops collecting once it has done at least 25% of its rollout and at least
`sync_frac` of all workers have finished theirs (a shared counter in the process group's
TCP store, one key per update), so one slow worker does not stall the rest.
"""

from __future__ import annotations

import os
import time

import torch
import torch.distributed as dist

MIN_ROLLOUT_FRACTION = 0.25


class Workers:
    """The data-parallel layer over an initialised torch.distributed process group."""

    def __init__(self, sync_frac: float = 0.6, store: dist.Store | None = None,
                 slow_rank: int = -1, slow_step_s: float = 0.0):  # fmt: skip
        self.rank, self.world_size = dist.get_rank(), dist.get_world_size()
        self.is_main = self.rank == 0
        self.sync_frac = sync_frac
        self.store = store if store is not None else _default_store()
        self.slow = slow_step_s if self.rank == slow_rank else 0.0  # tests slow a worker down
        self.preempted = 0  # rollouts this worker cut short
        self._update = 0

    def broadcast_module(self, module: torch.nn.Module) -> None:
        """Copy rank 0's parameters and buffers to every worker."""
        for t in list(module.parameters()) + list(module.buffers()):
            dist.broadcast(t.data, 0)

    def all_reduce_grads(self, params: list[torch.nn.Parameter]) -> None:
        """Average the gradients of `params` over workers, in one flat all-reduce."""
        grads = [p.grad for p in params if p.grad is not None]
        if not grads:
            return
        flat = torch.cat([g.reshape(-1) for g in grads])
        dist.all_reduce(flat)
        flat /= self.world_size
        offset = 0
        for g in grads:
            g.copy_(flat[offset : offset + g.numel()].view_as(g))
            offset += g.numel()

    def sum(self, values: list[float]) -> list[float]:
        """Element-wise sums over workers."""
        t = torch.tensor(values, dtype=torch.float64)
        dist.all_reduce(t)
        return t.tolist()

    def start_rollout(self, update: int) -> None:
        """Remember which update's counter to read."""
        self._update = update

    def preempt(self, t: int, t_len: int) -> bool:
        """The preemption rule: >= 25% of the rollout done and >= sync_frac workers finished."""
        if self.slow:
            time.sleep(self.slow)
        if t < MIN_ROLLOUT_FRACTION * t_len:
            return False
        finished = self.store.add(f"rollout_done_{self._update}", 0)
        stop = finished >= self.sync_frac * self.world_size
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


def init_from_env(sync_frac: float = 0.6):
    """Workers for a torchrun launch (WORLD_SIZE > 1 in the environment), else None."""
    if int(os.environ.get("WORLD_SIZE", "1")) <= 1:
        return None
    share_cores(int(os.environ.get("LOCAL_WORLD_SIZE", os.environ["WORLD_SIZE"])))
    if not dist.is_initialized():
        dist.init_process_group("gloo")  # the trainer's tensors live on the CPU
    return Workers(sync_frac)


def _free_port() -> int:
    """A TCP port free now on this machine (the next one up is the preemption store's)."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _entry(rank: int, world_size: int, port: int, fn, args: tuple) -> None:
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), RANK=str(rank),
                      WORLD_SIZE=str(world_size))  # fmt: skip
    share_cores(world_size)
    dist.init_process_group("gloo", init_method=f"tcp://127.0.0.1:{port}", rank=rank,
                            world_size=world_size)  # fmt: skip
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
    path or None), updates, out, and optionally slow_rank and slow_step_s.
    """
    from pathlib import Path

    from pirlnav.learn.ppo import PPOConfig, PPOTrainer
    from pirlnav.learn.runs import load_checkpoint, save_atomic
    from pirlnav.task.dataset import read_dataset
    from pirlnav.task.env import load_houses

    cfg = PPOConfig(**spec["cfg"])
    dataset = read_dataset(spec["episodes"])
    houses = load_houses(dataset, spec["houses"])
    init = load_checkpoint(spec["init"]) if spec.get("init") else None
    workers = Workers(cfg.sync_frac, slow_rank=spec.get("slow_rank", -1),
                      slow_step_s=spec.get("slow_step_s", 0.0))  # fmt: skip
    trainer = PPOTrainer(cfg, dataset, houses, init, None, workers)
    metrics, t0 = [], time.perf_counter()
    for _ in range(spec["updates"]):
        metrics.append(trainer.train_update())
    seconds = time.perf_counter() - t0
    flat = torch.cat([p.detach().flatten() for p in trainer.policy.parameters()])
    save_atomic({"params": flat, "metrics": metrics, "preempted": workers.preempted,
                 "steps": trainer.steps, "seconds": seconds},
                Path(spec["out"]) / f"rank-{rank}.pt")  # fmt: skip
