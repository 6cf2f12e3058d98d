"""DAgger: the FE expert labels the states the learner itself reaches (Ross et al., 2011).

BC trains on the expert's states only; on unseen episodes the policy drifts off them into
states no demo shows, and nothing taught it to recover (docs/agent-v1.md: BC plateaus at ~20%
val success whatever the demos, steps or weights). Here N envs run train episodes. At every
step the frontier-exploration expert, mapping from the same observations it always reads
(depth, semantics, GPS, compass, elevation), proposes its action: that is the label. The env
takes the expert's action with probability `beta` and the policy's sampled action otherwise,
and the expert is told which was taken. The policy then minimises BC's weighted cross-entropy
(`bc.bc_loss`) on those rollouts, starting from a BC checkpoint. The expert replans from its
map at every step, so its label from a state the learner chose is what it would do there.

`resume` continues the weights, optimiser and schedule; the envs start new episodes (the
expert's maps are not checkpointed), so a resumed run is not bit-identical to an unbroken one.
"""

from __future__ import annotations

from collections import deque

import numpy as np
import torch

from pirlnav.learn.bc import BCTrainer, step_weights
from pirlnav.learn.configs import DaggerConfig
from pirlnav.learn.demo_frames import observed
from pirlnav.learn.runs import RunDir
from pirlnav.policy.net import OBS_DTYPES
from pirlnav.sim.house import House
from pirlnav.task.dataset import EpisodeDataset
from pirlnav.task.env import ObjectNavEnv


class ExpertRelabeller:
    """N envs driven by a mix of the learner and the FE expert, whose actions are the labels.

    Each step: `labels()` (the expert's actions for the current observations, once per step),
    then `step(labels, policy_actions)`, which takes the expert's action with probability
    `beta` and the policy's otherwise, and returns what it took.
    """

    def __init__(self, env: ObjectNavEnv, beta: float, fe_style: str = "grid", seed: int = 0):
        from pirlnav.experts.frontier import FE_STYLES, FrontierExpert

        self.env, self.beta, self.seed = env, float(beta), int(seed)
        self.expert = FrontierExpert(env.num_envs, env.config.sim, seed=seed, **FE_STYLES[fe_style])
        self.episodes: deque = deque(maxlen=100)  # success of the last finished episodes
        self.restart(seed)

    def restart(self, seed: int) -> None:
        """Every env on a new episode (a seeded queue); the expert forgets its maps."""
        n = self.env.num_envs
        self.obs = self.env.reset(seed=seed)
        self.expert.reset(np.arange(n))
        self.rng = np.random.default_rng(seed)
        self.first = np.ones(n, bool)
        self.prev_actions = np.zeros(n, np.int64)
        self.prev_labels = np.full(n, -1, np.int64)
        self._labelled = False

    def labels(self) -> np.ndarray:
        """The expert's actions (N,) for the current observations."""
        if self._labelled:
            raise RuntimeError("labels() twice in one step: the expert's map would count twice")
        env, obs = self.env, self.obs
        elevation = env.position[:, 1] - env.start_position[:, 1]
        self._labelled = True
        return self.expert.act(obs, env.semantic_category(obs["semantic"]), elevation)

    def step(
        self, labels: np.ndarray, policy_actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, dict]:
        """Take each env's expert action (probability beta) or policy action; returns the
        actions taken, done and the env's info."""
        if not self._labelled:
            raise RuntimeError("step() before labels()")
        n = self.env.num_envs
        expert = self.rng.random(n) < self.beta
        taken = np.where(expert, labels, np.asarray(policy_actions, np.int64))
        self.obs, _, done, info = self.env.step(taken)
        self.expert.executed(taken)
        self.expert.reset(np.flatnonzero(done))
        for e in np.flatnonzero(done):
            self.episodes.append(float(info["success"][e]))
        self.first = done.copy()
        self.prev_actions = taken
        self.prev_labels = np.where(done, -1, labels)
        self._labelled = False
        return taken, done, info

    def success_rate(self) -> float:
        """Success of the last 100 finished episodes (NaN before any)."""
        return float(np.mean(self.episodes)) if self.episodes else float("nan")


class DaggerTrainer(BCTrainer):
    """BC's trainer on rollouts the learner drives and the FE expert labels."""

    progress_name = "dagger"

    def __init__(
        self,
        cfg: DaggerConfig,
        dataset: EpisodeDataset,
        houses: list[House],
        init_state: dict | None = None,
        run: RunDir | None = None,
    ):
        self._setup(cfg, run)
        if init_state is not None:
            from pirlnav.policy.net import load_policy_weights

            load_policy_weights(self.policy, init_state["policy"])
        env = ObjectNavEnv(dataset, houses, self.env_config(), shuffle=True)
        self.relabeller = ExpertRelabeller(env, cfg.beta, cfg.fe_style, cfg.seed)
        self.coef = cfg.inflection_coef or 1.0
        self.act_rng = torch.Generator().manual_seed(cfg.seed)  # CPU: the same on every device
        self._collect_stats: dict[str, float] = {}  # of the last rollout, logged with its update

    @torch.no_grad()
    def collect(self) -> dict[str, np.ndarray]:
        """One rollout: the policy acts (sampling) from the recurrent state `learn` starts
        from; the batch holds the expert's labels and the actions taken as previous actions."""
        rel, policy, device = self.relabeller, self.policy, self.device
        hidden = self.hidden.to(device).clone()
        obs_t, labels, prev, masks, weights = [], [], [], [], []
        overridden = agree = 0
        for _ in range(self.cfg.rollout_length):
            obs = rel.obs
            mask = (~rel.first).astype(np.float32)
            label = rel.labels()
            keys = policy.obs_keys
            t_obs = self.to_device({k: obs[k] for k in keys}, {k: OBS_DTYPES[k] for k in keys})
            m = torch.from_numpy(mask).to(device)
            logits, _, hidden = policy(
                t_obs, torch.from_numpy(rel.prev_actions).to(device), m, hidden
            )
            probs = torch.softmax(logits.float(), -1).cpu()
            action = torch.multinomial(probs, 1, generator=self.act_rng)[:, 0].numpy()
            obs_t.append(
                observed(
                    rel.env, obs, self.semantic_head is not None, keys, self.cfg.distance_aux > 0
                )
            )
            labels.append(label)
            prev.append(rel.prev_actions.copy())
            masks.append(mask)
            weights.append(
                step_weights(rel.first, label, rel.prev_labels, self.coef, self.cfg.stop_weight)
            )
            taken, _, _ = rel.step(label, action)
            overridden += int(np.sum(taken != action))
            agree += int(np.sum(action == label))
        batch = {k: np.stack([o[k] for o in obs_t]) for k in obs_t[0]}
        batch.update(
            labels=np.stack(labels),
            prev_actions=np.stack(prev),
            masks=np.stack(masks),
            weights=np.stack(weights).astype(np.float32),
        )
        steps = self.steps_per_update
        self._collect_stats = {
            "sampled_agreement": agree / steps,
            "expert_overrides": overridden / steps,
            "train_success": rel.success_rate(),
        }
        return batch

    def learn(self, batch) -> dict[str, float]:
        """BC's gradient steps, plus the last rollout's statistics: the policy's sampled
        agreement with the labels, the share of steps the expert overrode, and the success of
        the last 100 train episodes as driven (by the mix, at beta > 0)."""
        metrics = super().learn(batch)
        metrics.update(self._collect_stats)
        return metrics

    def source_state_dict(self) -> dict:
        """Nothing of the envs: a resume starts new episodes (see the module docstring)."""
        return {}

    def load_source_state_dict(self, state: dict) -> None:
        """New episodes from a queue seeded by the update count; the recurrent state is zero."""
        self.relabeller.restart(self.cfg.seed + 1 + int(state["update"]))
        self.hidden = self.policy.initial_hidden(self.cfg.num_envs).to(self.device)
