"""A trained policy as an evaluator agent: recurrent state and previous action per env.

The policy and its state live on `device`; the env's observations (numpy, from the CPU
renderer) are copied there each step (pinned buffers on CUDA) and the actions come back as
numpy. Sampled actions are drawn on the CPU from a CPU generator, so a seed gives the same
draws on every device.
"""

from __future__ import annotations

import numpy as np
import torch

from pirlnav.devices import resolve_device
from pirlnav.layout import load_checkpoint
from pirlnav.policy.net import OBS_DTYPES
from pirlnav.policy.transfer import HostToDevice


class PolicyAgent:
    """Acts with an ObjectNavPolicy, argmax (default) or sampled actions, on `device`."""

    def __init__(self, policy, sample: bool = False, seed: int = 0, device: str = "auto"):
        self.device = resolve_device(device)
        self.policy = policy.to(self.device).eval()
        self.sample = sample
        self.generator = torch.Generator().manual_seed(seed)
        self.to_device = HostToDevice(self.device)
        self.hidden = None
        self.prev = None
        self.masks = None

    @classmethod
    def from_checkpoint(
        cls, path, sample: bool = False, seed: int = 0, device: str = "auto"
    ) -> PolicyAgent:
        """Load the policy of a BC or RL checkpoint, written on any device, onto `device`
        (RunError names a bad file; DeviceError a device this machine lacks)."""
        from pirlnav.policy.net import policy_from_state

        target = resolve_device(device)  # a bad device fails before the file is read
        return cls(policy_from_state(load_checkpoint(path)), sample, seed, str(target))

    @property
    def image_size(self) -> int:
        """The resolution the policy was trained at."""
        return self.policy.cfg.image_size

    def reset(self, envs: np.ndarray) -> None:
        """Episodes start in these envs: zero their state, previous action 'start'."""
        n = int(np.max(envs)) + 1
        if self.hidden is None or self.hidden.shape[1] < n:
            self.hidden = self.policy.initial_hidden(n, self.device)
            self.prev = torch.zeros(n, dtype=torch.long, device=self.device)  # unread at start
            self.masks = torch.zeros(n, device=self.device)
        idx = torch.as_tensor(np.asarray(envs), dtype=torch.long, device=self.device)
        self.hidden[:, idx] = 0.0
        self.prev[idx] = 0
        self.masks[idx] = 0.0

    @torch.no_grad()
    def act(self, obs: dict, env) -> np.ndarray:
        """One action per env."""
        n = len(obs["gps"])
        keys = self.policy.obs_keys
        tensors = self.to_device({k: obs[k] for k in keys}, {k: OBS_DTYPES[k] for k in keys})
        logits, _, self.hidden[:, :n] = self.policy(
            tensors, self.prev[:n], self.masks[:n], self.hidden[:, :n]
        )
        if self.sample:
            probs = torch.softmax(logits.float(), -1).cpu()
            actions = torch.multinomial(probs, 1, generator=self.generator)[:, 0]
        else:
            actions = logits.argmax(-1)
        self.prev[:n] = actions.to(self.device)
        self.masks[:n] = 1.0
        return actions.cpu().numpy()
