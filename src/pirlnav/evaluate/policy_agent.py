"""A trained policy as an evaluator agent: recurrent state and previous action per env."""

from __future__ import annotations

import numpy as np
import torch

from pirlnav.learn.runs import load_checkpoint


class PolicyAgent:
    """Acts with an ObjectNavPolicy, argmax (default) or sampled actions."""

    def __init__(self, policy, sample: bool = False, seed: int = 0):
        self.policy = policy.eval()
        self.sample = sample
        self.generator = torch.Generator().manual_seed(seed)
        self.hidden = None
        self.prev = None
        self.masks = None

    @classmethod
    def from_checkpoint(cls, path, sample: bool = False, seed: int = 0,
                        device: str = "cpu") -> PolicyAgent:
        """Load the policy of a BC or RL checkpoint (RunError names a bad file)."""
        from pirlnav.policy.net import policy_from_state

        return cls(policy_from_state(load_checkpoint(path)), sample, seed)

    @property
    def image_size(self) -> int:
        """The resolution the policy was trained at."""
        return self.policy.cfg.image_size

    def reset(self, envs: np.ndarray) -> None:
        """Episodes start in these envs: zero their state, previous action 'start'."""
        n = int(np.max(envs)) + 1
        if self.hidden is None or self.hidden.shape[1] < n:
            self.hidden = self.policy.initial_hidden(n)
            self.prev = torch.zeros(n, dtype=torch.long)  # ignored where masks == 0
            self.masks = torch.zeros(n)
        idx = torch.as_tensor(np.asarray(envs), dtype=torch.long)
        self.hidden[:, idx] = 0.0
        self.prev[idx] = 0
        self.masks[idx] = 0.0

    @torch.no_grad()
    def act(self, obs: dict, env) -> np.ndarray:
        """One action per env."""
        from pirlnav.policy.net import obs_to_tensors

        n = len(obs["gps"])
        tensors = obs_to_tensors({k: obs[k] for k in ("rgb", "depth", "gps", "compass", "objectgoal")})
        logits, _, self.hidden[:, :n] = self.policy(tensors, self.prev[:n], self.masks[:n],
                                                    self.hidden[:, :n])  # fmt: skip
        if self.sample:
            actions = torch.multinomial(torch.softmax(logits, -1), 1, generator=self.generator)[:, 0]
        else:
            actions = logits.argmax(-1)
        self.prev[:n] = actions
        self.masks[:n] = 1.0
        return actions.numpy()
