"""Recurrent PPO with GAE, per-group learning rates and the finetune recipes; DD-PPO ready.

Each update: N envs act for `rollout_length` steps with actions *sampled* from the current
policy (in phase 1 that is the frozen BC policy), then `ppo_epochs` passes over `num_minibatches`
groups of envs minimise  -clipped surrogate + value_loss_coef * 0.5 (R - V)^2
- entropy_coef * H(pi)  (+ rho * KL(pi_BC || pi) for VPT, with its gradient). The paper's
numbers are the defaults (REFERENCE.md "RL finetuning"). Rates come from the recipe
(`learn/finetune.py`) at the env steps done so far; a group at rate 0 gets no gradient at all.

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
from collections import deque
from dataclasses import asdict, dataclass, replace

import numpy as np
import torch
import torch.nn.functional as F

from pirlnav.config import EnvConfig, SimConfig, TaskConfig
from pirlnav.learn.bc import bc_loss, inflection_coefficient, replay_rollout
from pirlnav.learn.finetune import GROUPS, learning_rates, recipe, resolve_steps
from pirlnav.learn.rollout import RolloutStorage, gae
from pirlnav.learn.runs import RunDir
from pirlnav.sim.house import House
from pirlnav.task.dataset import EpisodeDataset
from pirlnav.task.env import ObjectNavEnv

POLICY_OBS = ("rgb", "depth", "gps", "compass", "objectgoal")


@dataclass
class PPOConfig:
    """PPO / DD-PPO hyperparameters; defaults are the paper's (REFERENCE.md, paper Table 8)."""

    recipe: str = "pirlnav"
    """Finetune recipe (learn/finetune.py RECIPES); `scratch` is PPO from random weights."""
    preset: str = "tiny"
    """Policy preset when not loading BC weights (`scratch`)."""
    num_envs: int = 16
    """Environments per worker (paper: 8 per GPU on 16 GPUs)."""
    rollout_length: int = 64
    """Steps per env per update (paper: 64)."""
    ppo_epochs: int = 2
    """Passes over each rollout (paper: 2; public code: 4)."""
    num_minibatches: int = 2
    """Groups of envs per epoch, one gradient step each (paper: 2)."""
    clip: float = 0.2
    """PPO ratio clip (paper: 0.2)."""
    gamma: float = 0.99
    """Discount (paper: 0.99)."""
    gae_lambda: float = 0.95
    """GAE lambda, the paper's tau (0.95)."""
    value_loss_coef: float = 0.5
    """Weight of 0.5 (R - V)^2 (paper: 0.5)."""
    entropy_coef: float = 0.01
    """Entropy bonus (public code: 0.01; VPT replaces it by the KL term)."""
    normalize_advantage: bool = False
    """Paper: no advantage normalisation."""
    max_grad_norm: float = 0.2
    """Gradient-norm clip (paper: 0.2)."""
    eps: float = 1e-5
    """Adam epsilon (paper: 1e-5)."""
    critic_lr: float = 2.5e-4
    """Critic rate in phase 1 and at the window's start (paper: 2.5e-4)."""
    final_lr: float = 1.5e-5
    """Actor and critic rate after the window; naive and VPT use it throughout (paper: 1.5e-5)."""
    scratch_lr: float = 2.5e-4
    """Rate of every group for PPO from scratch (habitat's PPO default)."""
    critic_until: float = 8e6
    """End of phase 1 / start of the window, env steps; <= 1 means a fraction of total_steps."""
    warmup_until: float = 12e6
    """End of the window, env steps; <= 1 means a fraction (paper: 8M -> 12M)."""
    kl_coef: float = 0.2
    """VPT: rho at the start (paper: 0.2)."""
    kl_decay: float = 0.995
    """VPT: rho is multiplied by this after each update (paper: 0.995)."""
    sync_frac: float = 0.6
    """DD-PPO: preempt once this fraction of workers finished their rollout (paper: 0.6)."""
    demos: str | None = None
    """DAPG recipe: the demo dataset folder replayed for its BC loss."""
    bc_loss_coef: float = 0.1
    """DAPG: weight of the inflection-weighted BC loss at the start."""
    bc_loss_decay: float = 0.999
    """DAPG: the weight is multiplied by this after each update."""
    bc_envs: int = 16
    """DAPG: envs replaying demos, rollout_length steps per update, split into the PPO
    minibatches."""
    slack_reward: float = 0.0
    """Reward added every step (paper: none; the public code's -1e-3 is never read)."""
    distance_reward: float = 0.0
    """Weight of the decrease in geodesic distance to the goal per step (paper: 0, sparse
    success only; PPO from scratch here uses it as a reference, docs/agent.md)."""
    total_steps: int = 1_000_000
    """Env steps of experience over all workers (paper: 300M)."""
    success_window: int = 100
    """Training episodes in the running success / SPL means."""
    checkpoint_every: int = 10
    """Updates between checkpoints (last.pt)."""
    keep_every: int = 0
    """Updates between kept checkpoints ckpt-STEP.pt (0: never)."""
    seed: int = 0
    """Seed of the weights (scratch), action sampling and episode order."""
    device: str = "auto"
    """Where the policy, rollouts and updates live: auto (CUDA when available), cpu, cuda[:N]."""
    amp: bool = False
    """bf16 autocast of the forward passes on CUDA (no effect on the CPU)."""

    def validate(self) -> None:
        """ValueError naming the first bad field."""
        recipe(self.recipe)
        for name in ("num_envs", "rollout_length", "ppo_epochs", "num_minibatches",
                     "total_steps", "success_window"):  # fmt: skip
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be at least 1, got {getattr(self, name)}")
        if self.num_envs < self.num_minibatches:
            raise ValueError(f"num_envs ({self.num_envs}) must be at least num_minibatches "
                             f"({self.num_minibatches})")  # fmt: skip
        if not 0 < self.sync_frac <= 1:
            raise ValueError(f"sync_frac must be in (0, 1], got {self.sync_frac}")
        if min(self.critic_until, self.warmup_until) < 0:
            raise ValueError("critic_until and warmup_until must be >= 0")
        if recipe(self.recipe).critic_phase:
            for name in ("critic_until", "warmup_until"):
                at = resolve_steps(getattr(self, name), self.total_steps)
                if at >= self.total_steps:
                    raise ValueError(
                        f"{name} (--{name.replace('_', '-')}) is at step {at:,.0f}, at or past the end of the run "
                        f"({self.total_steps:,} steps), so the actor would never train fully; "
                        f"give it as a fraction of the run (e.g. 0.1) or train longer"
                    )

    def resolved(self) -> PPOConfig:
        """A copy whose window boundaries are absolute env steps (fractions resolved against
        total_steps), as saved in a run's config.json, so a resume with other --steps keeps
        them where they were."""
        return replace(self, critic_until=resolve_steps(self.critic_until, self.total_steps),
                       warmup_until=resolve_steps(self.warmup_until, self.total_steps))  # fmt: skip


def kl_divergence(bc_logits: torch.Tensor, logits: torch.Tensor) -> torch.Tensor:
    """KL(pi_BC || pi) per step over the last axis; differentiable in `logits` (VPT's term; the
    public code computes it under no_grad, so it never shapes the policy)."""
    bc_logp = F.log_softmax(bc_logits, -1)
    return (bc_logp.exp() * (bc_logp - F.log_softmax(logits, -1))).sum(-1)


class SingleProcess:
    """The data-parallel layer for one process: nothing to share, never preempted."""

    rank, world_size, is_main = 0, 1, True

    def broadcast_module(self, module: torch.nn.Module) -> None:
        """Make every worker's weights rank 0's."""

    def all_reduce_grads(self, params: list[torch.nn.Parameter]) -> None:
        """Average gradients over workers."""

    def sum(self, values: list[float]) -> list[float]:
        """Element-wise sums over workers."""
        return list(values)

    def start_rollout(self, update: int) -> None:
        """A new rollout begins (DD-PPO: its preemption counter)."""

    def preempt(self, t: int, t_len: int) -> bool:
        """Stop collecting now (DD-PPO preemption rule)."""
        return False

    def finish_rollout(self, update: int) -> None:
        """This worker has collected its rollout."""


class PPOTrainer:
    """PPO on ObjectNav envs with a finetune recipe; see the module docstring."""

    def __init__(self, cfg: PPOConfig, dataset: EpisodeDataset, houses: list[House],
                 init_state: dict | None = None, run: RunDir | None = None,
                 workers=None, demos=None, demo_houses: list[House] | None = None):  # fmt: skip
        from pirlnav.policy.config import preset
        from pirlnav.policy.net import ObjectNavPolicy, policy_from_state

        cfg.validate()
        self.cfg, self.run = cfg, run
        self.workers = workers or SingleProcess()
        self.recipe = recipe(cfg.recipe)
        if self.recipe.from_bc and init_state is None:
            raise ValueError(f"recipe {cfg.recipe} finetunes a BC policy: give its checkpoint")
        torch.manual_seed(cfg.seed)
        gen = torch.Generator().manual_seed(cfg.seed)
        if self.recipe.from_bc:
            self.policy = policy_from_state(init_state)
            if self.recipe.critic_init != "random":
                std = 1e-3 if self.recipe.critic_init == "near_zero" else 0.0
                self.policy.init_critic_near_zero(std, gen)
            else:
                torch.nn.init.orthogonal_(self.policy.critic.weight, generator=gen)
                torch.nn.init.zeros_(self.policy.critic.bias)
        else:
            self.policy = ObjectNavPolicy(preset(cfg.preset), gen)
        self.workers.broadcast_module(self.policy)
        self.policy_cfg = self.policy.cfg
        self.bc_policy = None
        if self.recipe.kl_to_bc:
            self.bc_policy = copy.deepcopy(self.policy).requires_grad_(False)
        groups = self.policy.parameter_groups()
        self.optimizer = torch.optim.Adam(
            [{"params": groups[g], "name": g, "lr": 0.0} for g in GROUPS], lr=0.0, eps=cfg.eps
        )
        # Frozen throughout: the update reuses the GRU inputs computed while acting.
        self.cache_features = {"visual_encoder", "embeddings"} <= set(self.recipe.frozen)
        size = self.policy_cfg.image_size
        task = TaskConfig(slack_reward=cfg.slack_reward, distance_reward_scale=cfg.distance_reward)
        env_cfg = EnvConfig(sim=SimConfig(height=size, width=size), task=task,
                            num_envs=cfg.num_envs, seed=cfg.seed + 1000 * self.workers.rank)
        self.env = ObjectNavEnv(dataset, houses, env_cfg, shuffle=True)
        self.obs = self.env.reset()
        n = cfg.num_envs
        self.hidden = self.policy.initial_hidden(n)
        self.bc_hidden = self.policy.initial_hidden(n)
        self.prev_actions = torch.zeros(n, dtype=torch.long)
        self.masks = torch.zeros(n)
        self.storage = RolloutStorage(
            cfg.rollout_length, n, self.hidden, size,
            self.policy.rnn_input_size if self.cache_features else None,
            tuple(k for k in POLICY_OBS if k != "depth" or self.policy_cfg.use_depth),
            self.policy_cfg.num_actions, self.bc_policy is not None,
        )  # fmt: skip
        self.sample_rng = torch.Generator().manual_seed(cfg.seed + 7919 * self.workers.rank)
        self.episodes: deque = deque(maxlen=cfg.success_window)
        self.update = 0
        self.steps = 0
        self.rho = cfg.kl_coef
        self.demo_replay = None
        self.bc_coef = cfg.bc_loss_coef
        if self.recipe.bc_loss:
            from pirlnav.experts.replay import DemoReplayer

            if demos is None:
                raise ValueError(f"recipe {cfg.recipe} replays demos: give --demos")
            demo_cfg = EnvConfig(sim=env_cfg.sim, num_envs=cfg.bc_envs,
                                 seed=cfg.seed + 1000 * self.workers.rank + 17)  # fmt: skip
            self.demo_replay = DemoReplayer(demos, demo_houses or houses, demo_cfg, shuffle=True)
            self.demo_coef = inflection_coefficient(demos)
            self.demo_hidden = self.policy.initial_hidden(cfg.bc_envs)

    # -- schedule -----------------------------------------------------------------------

    def learning_rates(self, step: float | None = None) -> dict[str, float]:
        """Each group's rate at `step` env steps (default: now)."""
        c = self.cfg
        return learning_rates(self.recipe, self.steps if step is None else step, c.total_steps,
                              c.critic_until, c.warmup_until, c.critic_lr, c.final_lr,
                              c.scratch_lr)  # fmt: skip

    def _apply_rates(self) -> dict[str, float]:
        rates = self.learning_rates()
        for group in self.optimizer.param_groups:
            lr = rates[group["name"]]
            group["lr"] = lr
            for p in group["params"]:
                p.requires_grad_(lr > 0)
        return rates

    # -- acting -------------------------------------------------------------------------

    def _policy_obs(self, obs: dict) -> dict[str, torch.Tensor]:
        from pirlnav.policy.net import obs_to_tensors

        return obs_to_tensors({k: obs[k] for k in POLICY_OBS if k in obs})

    @torch.no_grad()
    def collect(self) -> dict[str, float]:
        """One rollout (maybe preempted); returns finished-episode counts."""
        p, st = self.policy, self.storage
        st.start(self.hidden)
        self.workers.start_rollout(self.update)
        done_eps = succ = 0
        env_s = 0.0
        while not st.full() and not self.workers.preempt(st.t, st.t_len):
            obs = self._policy_obs(self.obs)
            x = p.embed(obs, self.prev_actions, self.masks)
            logits, value, self.hidden = p.heads(x[None], self.masks[None], self.hidden)
            logits, value = logits[0], value[0, :, 0]
            probs = torch.softmax(logits, -1)
            action = torch.multinomial(probs, 1, generator=self.sample_rng)[:, 0]
            step = {"prev_actions": self.prev_actions, "masks": self.masks, "actions": action,
                    "logprobs": torch.log(probs.gather(1, action[:, None])[:, 0]),
                    "values": value}  # fmt: skip
            if self.bc_policy is not None:
                bc_logits, _, self.bc_hidden = self.bc_policy.heads(x[None], self.masks[None],
                                                                    self.bc_hidden)  # fmt: skip
                step["bc_logits"] = bc_logits[0]
            step.update({"features": x} if self.cache_features else {k: obs[k] for k in st.obs})
            t_env = time.perf_counter()
            self.obs, reward, done, info = self.env.step(action.numpy())
            env_s += time.perf_counter() - t_env
            step["rewards"] = torch.from_numpy(reward)
            step["dones"] = torch.from_numpy(done)
            st.insert(step)
            self.prev_actions = action
            self.masks = torch.from_numpy((~done).astype(np.float32))
            for e in np.flatnonzero(done):
                self.episodes.append((float(info["success"][e]), float(info["spl"][e]),
                                      float(info["soft_spl"][e])))  # fmt: skip
            done_eps += int(done.sum())
            succ += int(info["success"][done].sum())
        self.workers.finish_rollout(self.update)
        return {"episodes": done_eps, "successes": succ, "steps": st.t * st.n, "env_s": env_s}

    # -- learning -----------------------------------------------------------------------

    def _evaluate_actions(self, envs: torch.Tensor, t_len: int):
        """Logits and values (T, n, .) of the stored steps of `envs`, with gradients."""
        p, st = self.policy, self.storage
        masks = st.masks[:t_len, envs]
        if self.cache_features:
            x = st.features[:t_len, envs]
        else:
            flat = {k: v[:t_len, envs].flatten(0, 1) for k, v in st.obs.items()}
            x = p.embed(flat, st.prev_actions[:t_len, envs].flatten(), masks.flatten())
            x = x.view(t_len, len(envs), -1)
        logits, values, _ = p.heads(x, masks, st.hidden0[:, envs])
        return logits, values[..., 0]

    def learn(self, demo_batch: dict | None = None) -> dict[str, float]:
        """PPO epochs over the stored rollout (plus the DAPG BC loss on `demo_batch`)."""
        cfg, st, p = self.cfg, self.storage, self.policy
        demo_chunks = (np.array_split(np.arange(cfg.bc_envs), cfg.num_minibatches)
                       if demo_batch is not None else [])  # fmt: skip
        t_len = st.t
        with torch.no_grad():
            obs = self._policy_obs(self.obs)
            x = p.embed(obs, self.prev_actions, self.masks)
            next_value = p.heads(x[None], self.masks[None], self.hidden)[1][0, :, 0]
        adv, returns = gae(st.rewards[:t_len], st.values[:t_len], st.dones[:t_len], next_value,
                           cfg.gamma, cfg.gae_lambda)  # fmt: skip
        if cfg.normalize_advantage:
            adv = (adv - adv.mean()) / (adv.std() + 1e-5)
        trainable = [q for q in p.parameters() if q.requires_grad]
        sums = {k: 0.0 for k in ("policy_loss", "value_loss", "entropy", "kl_bc", "clip_frac",
                                 "approx_kl", "grad_norm", "bc_loss")}  # fmt: skip
        count = 0
        for _ in range(cfg.ppo_epochs):
            order = torch.randperm(st.n, generator=self.sample_rng)
            for envs in order.tensor_split(cfg.num_minibatches):
                logits, values = self._evaluate_actions(envs, t_len)
                logp_all = F.log_softmax(logits, -1)
                a = st.actions[:t_len, envs]
                logp = logp_all.gather(-1, a[..., None])[..., 0]
                ratio = torch.exp(logp - st.logprobs[:t_len, envs])
                mb_adv = adv[:, envs]
                surrogate = torch.min(ratio * mb_adv,
                                      ratio.clamp(1 - cfg.clip, 1 + cfg.clip) * mb_adv)  # fmt: skip
                policy_loss = -surrogate.mean()
                value_loss = 0.5 * (returns[:, envs] - values).pow(2).mean()
                entropy = -(logp_all.exp() * logp_all).sum(-1).mean()
                loss = policy_loss + cfg.value_loss_coef * value_loss
                kl_bc = torch.zeros(())
                if self.bc_policy is not None:
                    kl_bc = kl_divergence(st.bc_logits[:t_len, envs], logits).mean()
                    loss = loss + self.rho * kl_bc
                else:
                    loss = loss - cfg.entropy_coef * entropy
                demo_loss = torch.zeros(())
                if demo_chunks:
                    chunk = demo_chunks[count % len(demo_chunks)]
                    demo_loss, _, _, h = bc_loss(p, demo_batch, chunk, self.demo_hidden[:, chunk])
                    loss = loss + self.bc_coef * demo_loss
                    if count >= len(demo_chunks) * (cfg.ppo_epochs - 1):  # the last epoch's
                        self.demo_hidden[:, chunk] = h.detach()
                self.optimizer.zero_grad(set_to_none=True)
                if trainable:
                    loss.backward()
                    self.workers.all_reduce_grads(trainable)
                    norm = torch.nn.utils.clip_grad_norm_(trainable, cfg.max_grad_norm)
                    self.optimizer.step()
                    sums["grad_norm"] += float(norm)
                with torch.no_grad():
                    sums["policy_loss"] += float(policy_loss)
                    sums["value_loss"] += float(value_loss)
                    sums["entropy"] += float(entropy)
                    sums["kl_bc"] += float(kl_bc)
                    sums["bc_loss"] += float(demo_loss)
                    sums["clip_frac"] += float(((ratio - 1).abs() > cfg.clip).float().mean())
                    sums["approx_kl"] += float((st.logprobs[:t_len, envs] - logp).mean())
                count += 1
        return {k: v / count for k, v in sums.items()}

    def train_update(self) -> dict[str, float]:
        """Collect one rollout and learn from it; returns the update's metrics."""
        t0 = time.perf_counter()
        rates = self._apply_rates()
        counts = self.collect()
        demo_batch = None
        if self.demo_replay is not None and rates["actor"] > 0:  # nothing to shape before
            demo_batch = replay_rollout(self.demo_replay, self.cfg.rollout_length, self.demo_coef)
        t1 = time.perf_counter()
        losses = self.learn(demo_batch)
        t2 = time.perf_counter()
        w = self.workers
        keys = sorted(losses)
        window = np.array(self.episodes) if self.episodes else np.zeros((0, 3))
        totals = w.sum([counts["steps"], counts["episodes"], counts["successes"],
                        float(window[:, 0].sum()), float(window[:, 1].sum()),
                        float(window[:, 2].sum()), float(len(window)),
                        *[losses[k] for k in keys]])  # fmt: skip
        steps, eps, succ, w_succ, w_spl, w_soft, w_n = totals[:7]
        self.steps += int(steps)
        self.update += 1
        metrics = {k: v / w.world_size for k, v in zip(keys, totals[7:], strict=True)}
        metrics.update(
            success=w_succ / w_n if w_n else float("nan"),
            spl=w_spl / w_n if w_n else float("nan"),
            soft_spl=w_soft / w_n if w_n else float("nan"),
            episodes=int(eps), update_steps=int(steps),
            rollout_success=succ / eps if eps else float("nan"),
            rho=self.rho if self.bc_policy is not None else 0.0,
            rollout_s=t1 - t0, env_s=counts["env_s"], learn_s=t2 - t1,
            steps_per_s=steps / (t2 - t0),
            **{f"lr_{g}": rates[g] for g in ("actor", "critic", "rnn")},
        )  # fmt: skip
        metrics["bc_loss_coef"] = self.bc_coef if self.demo_replay is not None else 0.0
        if self.bc_policy is not None:
            self.rho *= self.cfg.kl_decay
        if demo_batch is not None:
            self.bc_coef *= self.cfg.bc_loss_decay
        return metrics

    @property
    def num_updates(self) -> int:
        """Updates to total_steps at full-length rollouts."""
        per = self.cfg.num_envs * self.cfg.rollout_length * self.workers.world_size
        return math.ceil(self.cfg.total_steps / per)

    # -- checkpoints --------------------------------------------------------------------

    def state_dict(self) -> dict:
        """Everything needed to continue exactly: weights, optimiser, envs, RNGs, windows."""
        return {
            "policy": self.policy.state_dict(),
            "policy_config": asdict(self.policy_cfg),
            "ppo_config": asdict(self.cfg),
            "bc_policy": None if self.bc_policy is None else self.bc_policy.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "env": self.env.state_dict(),
            "hidden": self.hidden.clone(),
            "bc_hidden": self.bc_hidden.clone(),
            "prev_actions": self.prev_actions.clone(),
            "masks": self.masks.clone(),
            "episodes": list(self.episodes),
            "update": self.update,
            "steps": self.steps,
            "rho": self.rho,
            "bc_coef": self.bc_coef,
            "demo_replay": None if self.demo_replay is None else self.demo_replay.state_dict(),
            "demo_hidden": None if self.demo_replay is None else self.demo_hidden.clone(),
            "torch_rng": torch.get_rng_state(),
            "sample_rng": self.sample_rng.get_state(),
        }

    def load_state_dict(self, state: dict, envs: bool = True) -> None:
        """Continue from a state_dict (same episodes, houses and config). `envs=False` keeps
        this worker's envs and recurrent state as they are (DD-PPO ranks other than 0 have no
        saved env state; their episodes restart)."""
        self.policy.load_state_dict(state["policy"])
        if self.bc_policy is not None and state.get("bc_policy") is not None:
            self.bc_policy.load_state_dict(state["bc_policy"])
        self._apply_rates()  # the same parameters need gradients as when it was saved
        self.optimizer.load_state_dict(state["optimizer"])
        if envs:
            self.env.load_state_dict(state["env"])
            self.obs = self.env.observe()
            self.hidden, self.bc_hidden = state["hidden"].clone(), state["bc_hidden"].clone()
            self.prev_actions, self.masks = state["prev_actions"].clone(), state["masks"].clone()
            self.episodes = deque(state["episodes"], maxlen=self.cfg.success_window)
        self.update, self.steps, self.rho = int(state["update"]), int(state["steps"]), state["rho"]
        self.bc_coef = state.get("bc_coef", self.cfg.bc_loss_coef)
        if self.demo_replay is not None and envs and state.get("demo_replay") is not None:
            self.demo_replay.load_state_dict(state["demo_replay"])
            self.demo_hidden = state["demo_hidden"].clone()
        torch.set_rng_state(state["torch_rng"])
        self.sample_rng.set_state(state["sample_rng"])

    def train(self, progress: bool = True, max_updates: int | None = None) -> dict[str, float]:
        """Train to total_steps (or `max_updates` more updates), logging and checkpointing."""
        from tqdm import tqdm

        main = self.workers.is_main
        bar = tqdm(total=self.cfg.total_steps, initial=min(self.steps, self.cfg.total_steps),
                   unit="step", unit_scale=True, desc=self.cfg.recipe, dynamic_ncols=True,
                   disable=None if (progress and main) else True)  # fmt: skip
        metrics: dict[str, float] = {}
        done_updates = 0
        while self.steps < self.cfg.total_steps and (max_updates is None
                                                     or done_updates < max_updates):  # fmt: skip
            before = self.steps
            metrics = self.train_update()
            done_updates += 1
            bar.update(min(self.steps, self.cfg.total_steps) - min(before, self.cfg.total_steps))
            bar.set_postfix(success=f"{metrics['success']:.2f}",
                            vloss=f"{metrics['value_loss']:.3f}",
                            sps=f"{metrics['steps_per_s']:.0f}")  # fmt: skip
            if self.run is not None and main:
                self.run.log(self.steps, metrics)
                last = self.steps >= self.cfg.total_steps
                if last or self.update % self.cfg.checkpoint_every == 0:
                    keep = bool(self.cfg.keep_every) and self.update % self.cfg.keep_every == 0
                    self.run.save(self.state_dict(), self.steps, keep=keep or last)
        bar.close()
        return metrics
