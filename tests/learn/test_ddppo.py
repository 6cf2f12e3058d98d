"""DD-PPO on two gloo workers: the same weights everywhere, the same update as one process on
the same data, step-weighted gradients, preemption without sleeps, per-rank resume."""

from dataclasses import asdict, replace
from pathlib import Path

import torch
import torch.distributed as dist

from pirlnav.layout import load_checkpoint, save_atomic
from pirlnav.learn.configs import PPOConfig
from pirlnav.learn.distributed import Workers, spawn_local, train_worker, workers_needed
from pirlnav.learn.finetune import learning_rates
from pirlnav.learn.ppo import PPOTrainer, SingleProcess
from pirlnav.learn.updater import PPOUpdater
from pirlnav.policy.net import policy_from_state
from pirlnav.task.dataset import read_dataset
from pirlnav.task.env import load_houses


def test_workers_needed_is_habitats_rule():
    assert workers_needed(0.6, 2) == 1  # `finished >= 0.6 * 2` would need both: never preempts
    assert workers_needed(0.6, 16) == 9 and workers_needed(0.6, 128) == 76
    assert workers_needed(1.0, 2) == 2 and workers_needed(0.1, 2) == 1  # at least one


def small(**kw):
    base = dict(
        num_envs=4, rollout_length=8, total_steps=4 * 8 * 10, critic_until=0.0, warmup_until=0.0
    )
    return PPOConfig(**{**base, **kw})


class BlockedWorkers(Workers):
    """Rank 1 stops half way through each rollout until rank 0 has finished its own, so it is
    preempted at exactly that step every update, however fast either process runs."""

    def preempt(self, t: int, t_len: int) -> bool:
        if self.rank == 1 and t < t_len // 2:
            return False  # not before the block: rank 0 may already be done at step 4
        if self.rank == 1 and t == t_len // 2:
            self.store.wait([f"released_{self._update}"])
        return super().preempt(t, t_len)

    def finish_rollout(self, update: int) -> None:
        super().finish_rollout(update)
        if self.rank == 0:
            self.store.set(f"released_{update}", "1")


def test_two_gloo_workers_stay_identical_and_preempt_a_blocked_one(ppo_world, tmp_path):
    root, folder = ppo_world["root"], ppo_world["folder"]
    cfg = asdict(small(rollout_length=16))  # the paper's sync_frac 0.6: one of two suffices
    assert cfg["sync_frac"] == 0.6
    spec = {
        "cfg": cfg,
        "episodes": str(folder),
        "houses": str(root / "houses"),
        "init": str(root / "bc.pt"),
        "updates": 2,
        "out": str(tmp_path),
        "workers_class": BlockedWorkers,
    }
    spawn_local(2, train_worker, spec)
    r0, r1 = (torch.load(tmp_path / f"rank-{r}.pt", weights_only=False) for r in (0, 1))
    assert torch.equal(r0["params"], r1["params"])
    assert r1["preempted"] == 2 and r0["preempted"] == 0
    assert r0["steps"] == r1["steps"] == 2 * (4 * 16 + 4 * 8)  # rank 1 stopped at step 8 of 16
    assert [m["update_steps"] for m in r0["metrics"]] == [96, 96]


def fixed_rollout_worker(rank: int, spec: dict) -> None:
    """Learn from one half (by rank) of a saved rollout; also average a hand-set gradient."""
    data = torch.load(spec["data"], weights_only=False)
    workers = Workers(1.0)
    flat = learn_on(data, workers, torch.arange(2) + 2 * rank)
    p = torch.nn.Parameter(torch.zeros(3))
    p.grad = torch.full((3,), float(rank + 1))
    workers.all_reduce_grads([p], weight=float(rank + 1))  # weights 1 and 2: (1 + 4) / 3
    save_atomic({"params": flat, "weighted": p.grad}, Path(spec["out"]) / f"rank-{rank}.pt")


def learn_on(data: dict, workers, envs: torch.Tensor) -> torch.Tensor:
    """The weights after one PPO update (2 epochs, 1 minibatch) on the envs `envs` of a saved
    rollout, from its saved weights."""
    cfg = data["cfg"]
    policy = policy_from_state(data["init"])
    policy.load_state_dict(data["policy"])
    updater = PPOUpdater(
        cfg, policy, None, True, torch.Generator().manual_seed(0), workers, torch.device("cpu")
    )
    updater.apply_rates(learning_rates(data["schedule"], 0))
    updater.learn(data["storage"].subset(envs), data["next_value"][envs])
    return torch.cat([q.detach().flatten() for q in policy.parameters()])


def test_two_workers_on_two_halves_equal_one_process_on_the_whole(ppo_world, tmp_path):
    """Each worker's loss is a mean over its own steps; the step-weighted gradient average
    makes two workers with two envs each take exactly the step of one process with all four
    (one minibatch, so both see the same envs together)."""
    cfg = small(num_minibatches=1, final_lr=1e-3)
    tr = PPOTrainer(cfg, ppo_world["dataset"], ppo_world["houses"], ppo_world["bc"])
    tr._apply_rates()
    tr.collect()
    data = {
        "cfg": cfg,
        "init": ppo_world["bc"],
        "policy": tr.policy.state_dict(),
        "schedule": tr.schedule,
        "storage": tr.storage,
        "next_value": tr.collector.next_value(tr.policy),
    }
    torch.save(data, tmp_path / "rollout.pt")
    whole = learn_on(data, SingleProcess(), torch.arange(4))
    start = torch.cat([q.detach().flatten() for q in tr.policy.parameters()])
    assert not torch.allclose(whole, start)  # the update moved the weights
    spawn_local(
        2, fixed_rollout_worker, {"data": str(tmp_path / "rollout.pt"), "out": str(tmp_path)}
    )
    r0, r1 = (torch.load(tmp_path / f"rank-{r}.pt", weights_only=False) for r in (0, 1))
    assert torch.equal(r0["params"], r1["params"])
    assert torch.allclose(r0["params"], whole, atol=1e-6, rtol=1e-5)
    assert torch.allclose(r0["weighted"], torch.full((3,), 5 / 3))


def resume_worker(rank: int, spec: dict) -> None:
    """Train one update, checkpoint, train one more; then a fresh trainer resumes from the
    checkpoint and trains the same update: both ranks must repeat it exactly."""
    cfg = PPOConfig(**spec["cfg"])
    dataset = read_dataset(spec["episodes"])
    houses = load_houses(dataset, spec["houses"])
    init = load_checkpoint(spec["init"])
    workers = Workers(cfg.sync_frac)
    a = PPOTrainer(cfg, dataset, houses, init, None, workers)
    a.train_update()
    state = a.state_dict()  # every rank: it gathers
    ckpt = Path(spec["out"]) / "last.pt"
    if rank == 0:
        save_atomic(state, ckpt)
    dist.barrier()
    a.train_update()
    # a fresh run's counters: the first run's keys for update 1 are in the store already
    resumed = Workers(cfg.sync_frac, dist.PrefixStore("resumed", workers.store))
    b = PPOTrainer(cfg, dataset, houses, init, None, resumed)
    b.load_state_dict(load_checkpoint(ckpt))
    b.train_update()
    same = all(torch.equal(p, q) for p, q in zip(a.policy.parameters(), b.policy.parameters()))
    save_atomic(
        {
            "same": same,
            "rng_equal": torch.equal(a.sample_rng.get_state(), b.sample_rng.get_state()),
        },
        Path(spec["out"]) / f"rank-{rank}.pt",
    )


def test_resume_restores_every_ranks_envs_and_rngs(ppo_world, tmp_path):
    root, folder = ppo_world["root"], ppo_world["folder"]
    cfg = asdict(replace(small(), sync_frac=1.0))  # no preemption: timing cannot matter
    spec = {
        "cfg": cfg,
        "episodes": str(folder),
        "houses": str(root / "houses"),
        "init": str(root / "bc.pt"),
        "out": str(tmp_path),
    }
    spawn_local(2, resume_worker, spec)
    ckpt = load_checkpoint(tmp_path / "last.pt")
    assert ckpt["world_size"] == 2 and len(ckpt["workers"]) == 2
    w0, w1 = ckpt["workers"]
    assert not torch.equal(w0["sample_rng"], w1["sample_rng"])  # each rank's own noise
    assert any((w0["env"][k] != w1["env"][k]).any() for k in w0["env"] if k != "rng")
    for r in (0, 1):
        out = torch.load(tmp_path / f"rank-{r}.pt", weights_only=False)
        assert out["same"] and out["rng_equal"], (r, out)
