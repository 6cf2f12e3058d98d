"""The acting half of PPO: envs, the recurrent state between steps, the rollout storage and the
running episode statistics.

The simulator renders on the CPU; the policy and the storage live on `device`. On CUDA each
step's frames are copied into pinned host buffers and sent with `non_blocking=True`; the
action probabilities come back to the CPU once per step, where the action is sampled with the
worker's CPU generator (so a run's action noise is the same stream on every device, and a
checkpoint's generator state resumes anywhere). That one device-to-host copy also orders the
host: by the time the next frames are written into the pinned buffers, the previous upload has
finished (same stream, synchronised copy in between).
"""

from __future__ import annotations

import time
from collections import deque

import numpy as np
import torch

from pirlnav.devices import autocast
from pirlnav.learn.rollout import RolloutStorage
from pirlnav.policy.net import OBS_DTYPES, ObjectNavPolicy
from pirlnav.policy.transfer import HostToDevice
from pirlnav.task.env import ObjectNavEnv


class RolloutCollector:
    """N envs of one worker acting with a policy into a `RolloutStorage`."""

    def __init__(
        self,
        env: ObjectNavEnv,
        policy: ObjectNavPolicy,
        rollout_length: int,
        cache_features: bool,
        with_bc: bool,
        generator: torch.Generator,
        success_window: int,
        device: torch.device,
        amp: bool = False,
    ):
        self.env, self.device, self.amp = env, device, amp
        self.generator = generator  # CPU: action sampling (shared with the updater's shuffles)
        self.cache_features = cache_features
        n = env.num_envs
        cfg = policy.cfg
        self.obs_keys = policy.obs_keys
        self.to_device = HostToDevice(device)
        self.obs = env.reset()
        self.hidden = policy.initial_hidden(n).to(device)
        self.bc_hidden = policy.initial_hidden(n).to(device)
        self.prev_actions = torch.zeros(n, dtype=torch.long, device=device)
        self.masks = torch.zeros(n, device=device)
        self.storage = RolloutStorage(
            rollout_length,
            n,
            self.hidden,
            cfg.image_size,
            policy.rnn_input_size if cache_features else None,
            self.obs_keys,
            cfg.num_actions,
            with_bc,
            device,
        )
        self.episodes: deque = deque(maxlen=success_window)

    def policy_obs(self) -> dict[str, torch.Tensor]:
        """The observations the policy reads, as its tensors on the device."""
        keys = self.obs_keys
        return self.to_device({k: self.obs[k] for k in keys}, {k: OBS_DTYPES[k] for k in keys})

    @torch.no_grad()
    def collect(
        self, policy: ObjectNavPolicy, bc_policy: ObjectNavPolicy | None, workers, update: int
    ) -> dict[str, float]:
        """One rollout (maybe preempted by `workers`); returns finished-episode counts, the
        steps collected and the seconds spent in the env."""
        st = self.storage
        st.start(self.hidden)
        workers.start_rollout(update)
        done_eps = succ = 0
        env_s = 0.0
        while not st.full() and not workers.preempt(st.t, st.t_len):
            obs = self.policy_obs()
            with autocast(self.device, self.amp):
                x = policy.embed(obs, self.prev_actions, self.masks)
                logits, value, self.hidden = policy.heads(x[None], self.masks[None], self.hidden)
            logits, value = logits[0].float(), value[0, :, 0].float()
            probs = torch.softmax(logits, -1)
            action_cpu = torch.multinomial(probs.cpu(), 1, generator=self.generator)[:, 0]
            action = action_cpu.to(self.device, non_blocking=True)
            step = {
                "prev_actions": self.prev_actions,
                "masks": self.masks,
                "actions": action,
                "logprobs": torch.log(probs.gather(1, action[:, None])[:, 0]),
                "values": value,
            }
            if bc_policy is not None:
                with autocast(self.device, self.amp):
                    bc_logits, _, self.bc_hidden = bc_policy.heads(
                        x[None], self.masks[None], self.bc_hidden
                    )
                step["bc_logits"] = bc_logits[0].float()
            step.update({"features": x} if self.cache_features else {k: obs[k] for k in st.obs})
            t_env = time.perf_counter()
            self.obs, reward, done, info = self.env.step(action_cpu.numpy())
            env_s += time.perf_counter() - t_env
            step["rewards"] = torch.from_numpy(reward).to(self.device)
            step["dones"] = torch.from_numpy(done).to(self.device)
            st.insert(step)
            self.prev_actions = action
            self.masks = torch.from_numpy((~done).astype(np.float32)).to(self.device)
            for e in np.flatnonzero(done):
                self.episodes.append(
                    (float(info["success"][e]), float(info["spl"][e]), float(info["soft_spl"][e]))
                )
            done_eps += int(done.sum())
            succ += int(info["success"][done].sum())
        workers.finish_rollout(update)
        return {"episodes": done_eps, "successes": succ, "steps": st.t * st.n, "env_s": env_s}

    @torch.no_grad()
    def next_value(self, policy: ObjectNavPolicy) -> torch.Tensor:
        """The critic's value (N,) of the state after the rollout's last step (GAE's bootstrap)."""
        obs = self.policy_obs()
        with autocast(self.device, self.amp):
            x = policy.embed(obs, self.prev_actions, self.masks)
            value = policy.heads(x[None], self.masks[None], self.hidden)[1]
        return value[0, :, 0].float()

    def window(self) -> np.ndarray:
        """The running window of finished episodes: (n, 3) success, SPL, soft SPL."""
        return np.array(self.episodes) if self.episodes else np.zeros((0, 3))

    def state_dict(self) -> dict:
        """The envs, the recurrent state between steps and the episode window (CPU tensors)."""
        return {
            "env": self.env.state_dict(),
            "hidden": self.hidden.cpu().clone(),
            "bc_hidden": self.bc_hidden.cpu().clone(),
            "prev_actions": self.prev_actions.cpu().clone(),
            "masks": self.masks.cpu().clone(),
            "episodes": list(self.episodes),
        }

    def load_state_dict(self, state: dict) -> None:
        """Continue from what state_dict saved (on any device)."""
        self.env.load_state_dict(state["env"])
        self.obs = self.env.observe()
        self.hidden = state["hidden"].to(self.device, copy=True)
        self.bc_hidden = state["bc_hidden"].to(self.device, copy=True)
        self.prev_actions = state["prev_actions"].to(self.device, copy=True)
        self.masks = state["masks"].to(self.device, copy=True)
        self.episodes = deque(state["episodes"], maxlen=self.episodes.maxlen)
