"""Recurrent PPO with GAE, per-group learning rates and the finetune recipes; DD-PPO ready.

Each update: N envs act for `rollout_length` steps with actions *sampled* from the current
policy (in phase 1 that is the frozen BC policy), then `ppo_epochs` passes over `num_minibatches`
groups of envs minimise  -clipped surrogate + value_loss_coef * 0.5 (R - V)^2
- entropy_coef * H(pi)  (+ rho * KL(pi_BC || pi) for VPT, with its gradient). The paper's
numbers are the defaults (REFERENCE.md "RL finetuning"). Rates come from the recipe
(`learn/finetune.py`) at the env steps done so far; a group at rate 0 gets no gradient at all.

The pieces: `RolloutCollector` (`learn/collector.py`: envs, acting, the rollout storage,
episode statistics) and `PPOUpdater` (`learn/updater.py`: the losses, optimiser, clipping and
rates); `PPOTrainer` here is the schedule, the metric reduction, checkpoints and logging.

When the visual encoder and the embeddings are frozen (every BC recipe), the GRU inputs
computed while acting are stored and reused by the update instead of encoding the frames again:
the same numbers, a fraction of the work.

`workers` is the data-parallel layer (`learn/distributed.py`): a single process by default;
under DD-PPO it all-reduces gradients and metrics and may cut a rollout short (preemption).
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import asdict

import torch

from pirlnav.config import (
    EnvConfig,
    SimConfig,
    TaskConfig,
)
from pirlnav.devices import resolve_device
from pirlnav.learn.bc import inflection_coefficient, replay_rollout
from pirlnav.learn.collector import RolloutCollector
from pirlnav.learn.configs import PPOConfig
from pirlnav.learn.finetune import LRSchedule, learning_rates, recipe
from pirlnav.learn.runs import RunDir
from pirlnav.learn.updater import PPOUpdater, kl_divergence
from pirlnav.sim.house import House
from pirlnav.task.dataset import EpisodeDataset
from pirlnav.task.env import ObjectNavEnv

__all__ = ["PPOConfig", "PPOTrainer", "SingleProcess", "kl_divergence"]


class SingleProcess:
    """The data-parallel layer for one process: nothing to share, never preempted."""

    rank, world_size, is_main = 0, 1, True

    def device_for(self, spec: str) -> torch.device:
        """The torch device of `spec` (auto, cpu, cuda, cuda:N) for this process."""
        return resolve_device(spec)

    def broadcast_module(self, module: torch.nn.Module) -> None:
        """Make every worker's weights rank 0's."""

    def all_reduce_grads(self, params: list[torch.nn.Parameter], weight: float) -> None:
        """Average gradients over workers, each weighted by `weight` (its steps)."""

    def sum(self, values: dict[str, float]) -> dict[str, float]:
        """Sums over workers, key by key."""
        return dict(values)

    def gather(self, obj) -> list | None:
        """Every worker's `obj`, by rank, on rank 0 (None elsewhere)."""
        return [obj]

    def start_rollout(self, update: int) -> None:
        """A new rollout begins (DD-PPO: its preemption counter)."""

    def preempt(self, t: int, t_len: int) -> bool:
        """Stop collecting now (DD-PPO preemption rule)."""
        return False

    def finish_rollout(self, update: int) -> None:
        """This worker has collected its rollout."""


class PPOTrainer:
    """PPO on ObjectNav envs with a finetune recipe; see the module docstring.

    `init_state` is a loaded BC checkpoint (policy weights and config; `api.finetune`'s `init`
    is its path) for every recipe but `scratch`;
    `run` the run folder that rank 0 logs and checkpoints into; `workers` the data-parallel
    layer (default: one process); `demos`, `demo_houses` the DAPG recipe's demonstrations.
    """

    def __init__(
        self,
        cfg: PPOConfig,
        dataset: EpisodeDataset,
        houses: list[House],
        init_state: dict | None = None,
        run: RunDir | None = None,
        workers=None,
        demos=None,
        demo_houses: list[House] | None = None,
        frames_root=None,
    ):
        """`frames_root`: where DAPG's demo frame cache lives (DATA/frames); None (or
        cfg.frame_cache off) replays the demos through the simulator."""
        from pirlnav.policy.config import preset
        from pirlnav.policy.net import ObjectNavPolicy, policy_from_state, with_elevation

        cfg.validate()
        self.cfg, self.run = cfg, run
        self.workers = workers or SingleProcess()
        self.recipe = recipe(cfg.recipe)
        if self.recipe.from_bc and init_state is None:
            raise ValueError(f"recipe {cfg.recipe} finetunes a BC policy: give its checkpoint")
        self.device = self.workers.device_for(cfg.device)  # DeviceError where CUDA is absent
        self.schedule = LRSchedule.from_config(cfg)
        torch.manual_seed(cfg.seed)
        gen = torch.Generator().manual_seed(cfg.seed)
        if self.recipe.from_bc:
            self.policy = policy_from_state(init_state)
            if cfg.elevation:
                self.policy = with_elevation(self.policy)
            if self.recipe.critic_init != "random":
                std = 1e-3 if self.recipe.critic_init == "near_zero" else 0.0
                self.policy.init_critic_near_zero(std, gen)
            else:
                torch.nn.init.orthogonal_(self.policy.critic.weight, generator=gen)
                torch.nn.init.zeros_(self.policy.critic.bias)
        else:
            extra = {"elevation": True} if cfg.elevation else None
            self.policy = ObjectNavPolicy(preset(cfg.policy_preset, extra), gen)
        self.policy.to(self.device)
        self.workers.broadcast_module(self.policy)
        self.policy_cfg = self.policy.cfg
        self.bc_policy = None
        if self.recipe.kl_to_bc:
            self.bc_policy = copy.deepcopy(self.policy).requires_grad_(False)
        # Frozen throughout: the update reuses the GRU inputs computed while acting.
        cache_features = {"visual_encoder", "embeddings"} <= set(self.recipe.frozen)
        rank = self.workers.rank
        # one CPU generator per worker: action sampling and minibatch shuffles
        self.sample_rng = torch.Generator().manual_seed(cfg.seed + 7919 * rank)
        self.updater = PPOUpdater(
            cfg,
            self.policy,
            self.bc_policy,
            cache_features,
            self.sample_rng,
            self.workers,
            self.device,
            cfg.amp,
        )
        size = self.policy_cfg.image_size
        task = TaskConfig(slack_reward=cfg.slack_reward, distance_reward_scale=cfg.distance_reward)
        env_cfg = EnvConfig(
            sim=SimConfig(height=size, width=size),
            task=task,
            num_envs=cfg.num_envs,
            seed=cfg.seed + 1000 * rank,
        )
        self.collector = RolloutCollector(
            ObjectNavEnv(dataset, houses, env_cfg, shuffle=True),
            self.policy,
            cfg.rollout_length,
            cache_features,
            self.bc_policy is not None,
            self.sample_rng,
            cfg.success_window,
            self.device,
            cfg.amp,
        )
        self.update = 0
        self.steps = 0
        self.demo_replay = None
        if self.recipe.bc_loss:
            from pirlnav.experts.replay import DemoReplayer

            if demos is None:
                raise ValueError(f"recipe {cfg.recipe} replays demos: give --demos")
            demo_cfg = EnvConfig(
                sim=env_cfg.sim, num_envs=cfg.bc_envs, seed=cfg.seed + 1000 * rank + 17
            )
            frames = None
            if cfg.frame_cache and frames_root is not None:
                from pirlnav.learn.demo_frames import frame_cache

                frames = frame_cache(
                    demos,
                    demo_houses or houses,
                    env_cfg.sim,
                    self.policy.obs_keys,
                    False,
                    False,
                    frames_root,
                )
            if frames is None:
                self.demo_replay = DemoReplayer(
                    demos, demo_houses or houses, demo_cfg, shuffle=True
                )
            else:  # the same demos in the same envs at the same steps, read instead of rendered
                from pirlnav.learn.demo_frames import CachedReplayer

                self.demo_replay = CachedReplayer(
                    demos, frames, cfg.bc_envs, demo_cfg.seed, shuffle=True
                )
            self.demo_coef = inflection_coefficient(demos)
            self.demo_hidden = self.policy.initial_hidden(cfg.bc_envs).to(self.device)

    # -- the pieces' state, by their old names ------------------------------------------

    @property
    def env(self) -> ObjectNavEnv:
        """This worker's envs."""
        return self.collector.env

    @property
    def storage(self):
        """This worker's rollout storage."""
        return self.collector.storage

    @property
    def optimizer(self) -> torch.optim.Optimizer:
        """The optimiser of every parameter group."""
        return self.updater.optimizer

    @property
    def rho(self) -> float:
        """VPT's current KL weight."""
        return self.updater.rho

    @property
    def bc_coef(self) -> float:
        """DAPG's current BC-loss weight."""
        return self.updater.bc_coef

    # -- schedule -----------------------------------------------------------------------

    def learning_rates(self, step: float | None = None) -> dict[str, float]:
        """Each group's rate at `step` env steps (default: now)."""
        return learning_rates(self.schedule, self.steps if step is None else step)

    def _apply_rates(self) -> dict[str, float]:
        rates = self.learning_rates()
        self.updater.apply_rates(rates)
        return rates

    @property
    def num_updates(self) -> int:
        """Updates to total_steps at full-length rollouts."""
        per = self.cfg.num_envs * self.cfg.rollout_length * self.workers.world_size
        return math.ceil(self.cfg.total_steps / per)

    # -- one update ---------------------------------------------------------------------

    def collect(self) -> dict[str, float]:
        """One rollout (maybe preempted); returns finished-episode counts."""
        return self.collector.collect(self.policy, self.bc_policy, self.workers, self.update)

    def learn(self, demo_batch: dict | None = None) -> dict[str, float]:
        """PPO epochs over the stored rollout (plus the DAPG BC loss on `demo_batch`)."""
        next_value = self.collector.next_value(self.policy)
        demo_hidden = self.demo_hidden if demo_batch is not None else None
        return self.updater.learn(self.storage, next_value, demo_batch, demo_hidden)

    def train_update(self) -> dict[str, float]:
        """Collect one rollout and learn from it; returns the update's metrics."""
        t0 = time.perf_counter()
        rates = self._apply_rates()
        counts = self.collect()
        demo_batch = None
        if self.demo_replay is not None and rates["actor"] > 0:  # nothing to shape before
            demo_batch = replay_rollout(
                self.demo_replay, self.cfg.rollout_length, self.demo_coef, keys=self.policy.obs_keys
            )
        t1 = time.perf_counter()
        losses = self.learn(demo_batch)
        t2 = time.perf_counter()
        w = self.workers
        window = self.collector.window()
        totals = w.sum(
            {
                "steps": counts["steps"],
                "episodes": counts["episodes"],
                "successes": counts["successes"],
                "window_success": float(window[:, 0].sum()),
                "window_spl": float(window[:, 1].sum()),
                "window_soft_spl": float(window[:, 2].sum()),
                "window_n": float(len(window)),
                **{f"loss/{k}": v for k, v in losses.items()},
            }
        )
        steps, eps, succ, w_n = (totals[k] for k in ("steps", "episodes", "successes", "window_n"))
        self.steps += int(steps)
        self.update += 1
        metrics = {k: totals[f"loss/{k}"] / w.world_size for k in sorted(losses)}

        def window_mean(key: str) -> float:
            return totals[key] / w_n if w_n else float("nan")

        metrics.update(
            success=window_mean("window_success"),
            spl=window_mean("window_spl"),
            soft_spl=window_mean("window_soft_spl"),
            episodes=int(eps),
            update_steps=int(steps),
            rollout_success=succ / eps if eps else float("nan"),
            rho=self.rho if self.bc_policy is not None else 0.0,
            rollout_s=t1 - t0,
            env_s=counts["env_s"],
            learn_s=t2 - t1,
            steps_per_s=steps / (t2 - t0),
            **{f"lr_{g}": rates[g] for g in ("actor", "critic", "rnn")},
        )
        metrics["bc_loss_coef"] = self.bc_coef if self.demo_replay is not None else 0.0
        self.updater.decay(kl=self.bc_policy is not None, bc=demo_batch is not None)
        return metrics

    # -- checkpoints --------------------------------------------------------------------

    def worker_state(self) -> dict:
        """This worker's own state (CPU tensors): its envs, recurrent state, episode window,
        demo replay and random generators."""
        return {
            **self.collector.state_dict(),
            "demo_replay": None if self.demo_replay is None else self.demo_replay.state_dict(),
            "demo_hidden": None if self.demo_replay is None else self.demo_hidden.cpu().clone(),
            "torch_rng": torch.get_rng_state(),
            "sample_rng": self.sample_rng.get_state(),
        }

    def state_dict(self) -> dict | None:
        """Everything needed to continue exactly: weights, optimiser, schedule counters, and
        under "workers" every worker's own `worker_state`, by rank.

        Under DD-PPO every rank must call this together (it gathers the workers' states to
        rank 0 through the process group); rank 0 gets the checkpoint, the others None. One
        file holds the whole run, so a resume needs nothing but last.pt, and each rank gets
        back its own envs and action noise (rank 0's copied to all would correlate them).
        """
        ranks = self.workers.gather(self.worker_state())
        if ranks is None:
            return None
        return {
            "policy": {k: v.cpu() for k, v in self.policy.state_dict().items()},
            "policy_config": asdict(self.policy_cfg),
            "ppo_config": asdict(self.cfg),
            "bc_policy": None
            if self.bc_policy is None
            else {k: v.cpu() for k, v in self.bc_policy.state_dict().items()},
            "optimizer": _to_cpu(self.optimizer.state_dict()),
            "update": self.update,
            "steps": self.steps,
            "rho": self.rho,
            "bc_coef": self.bc_coef,
            "world_size": self.workers.world_size,
            "workers": ranks,
        }

    def load_state_dict(self, state: dict, envs: bool = True) -> None:
        """Continue from a state_dict (same episodes, houses and config), written on any
        device. Each rank takes its own saved worker state; `envs=False` keeps this worker's
        envs and recurrent state as they are (its RNGs are still restored). A rank the
        checkpoint has no state for (a resume on more workers) keeps its fresh envs and RNGs.
        Checkpoints of older versions (one worker's state at the top level) load as rank 0's.
        """
        self.policy.load_state_dict(state["policy"])
        if self.bc_policy is not None and state.get("bc_policy") is not None:
            self.bc_policy.load_state_dict(state["bc_policy"])
        self._apply_rates()  # the same parameters need gradients as when it was saved
        self.optimizer.load_state_dict(state["optimizer"])  # moves its state to the params'
        self.update, self.steps = int(state["update"]), int(state["steps"])
        self.updater.rho = state["rho"]
        self.updater.bc_coef = state.get("bc_coef", self.cfg.bc_loss_coef)
        ranks = state.get("workers", [state])
        rank = self.workers.rank
        if rank >= len(ranks):
            return
        mine = ranks[rank]
        if envs:
            self.collector.load_state_dict(mine)
            if self.demo_replay is not None and mine.get("demo_replay") is not None:
                self.demo_replay.load_state_dict(mine["demo_replay"])
                self.demo_hidden = mine["demo_hidden"].to(self.device, copy=True)
        torch.set_rng_state(mine["torch_rng"])
        self.sample_rng.set_state(mine["sample_rng"])

    def train(self, progress: bool = True, max_updates: int | None = None) -> dict[str, float]:
        """Train to total_steps (or `max_updates` more updates), logging and checkpointing."""
        from tqdm import tqdm

        main = self.workers.is_main
        bar = tqdm(
            total=self.cfg.total_steps,
            initial=min(self.steps, self.cfg.total_steps),
            unit="step",
            unit_scale=True,
            desc=self.cfg.recipe,
            dynamic_ncols=True,
            disable=None if (progress and main) else True,
        )
        metrics: dict[str, float] = {}
        done_updates = 0
        checkpoints = self.run is not None or self.workers.world_size > 1  # a collective
        while self.steps < self.cfg.total_steps and (
            max_updates is None or done_updates < max_updates
        ):
            before = self.steps
            metrics = self.train_update()
            done_updates += 1
            bar.update(min(self.steps, self.cfg.total_steps) - min(before, self.cfg.total_steps))
            bar.set_postfix(
                success=f"{metrics['success']:.2f}",
                vloss=f"{metrics['value_loss']:.3f}",
                sps=f"{metrics['steps_per_s']:.0f}",
            )
            if self.run is not None and main:
                self.run.log(self.steps, metrics)
            last = self.steps >= self.cfg.total_steps
            if checkpoints and (last or self.update % self.cfg.checkpoint_every == 0):
                state = self.state_dict()  # every rank: it gathers their states
                if self.run is not None and main:
                    keep = bool(self.cfg.keep_every) and self.update % self.cfg.keep_every == 0
                    self.run.save(state, self.steps, keep=keep or last)
        bar.close()
        return metrics


def _to_cpu(obj):
    """`obj` (nested dicts and lists of tensors) with every tensor on the CPU."""
    if isinstance(obj, torch.Tensor):
        return obj.cpu()
    if isinstance(obj, dict):
        return {k: _to_cpu(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_to_cpu(v) for v in obj]
    return obj
