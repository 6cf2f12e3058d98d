"""Rollout storage for recurrent PPO and generalised advantage estimation (GAE).

A rollout holds up to T steps of N envs. Step t stores what the policy saw (its GRU inputs
when the encoder and embeddings are frozen, else the raw observations), the previous action and
mask it was given, the action it sampled with its log-probability and value, and the reward and
`done` flag the env returned. `done[t]` means the episode ended with action t, so step t + 1
starts a new one (its mask is 0). DD-PPO workers may stop early (preemption), so a rollout's
length `t` can be below T. The storage lives on the trainer's device (the GPU when it has one).
"""

from __future__ import annotations

import copy

import torch
from torch import Tensor

OBS_SPECS = {  # key -> (dtype, trailing shape given the image size)
    "rgb": (torch.uint8, lambda s: (s, s, 3)),
    "depth": (torch.float32, lambda s: (s, s, 1)),
    "gps": (torch.float32, lambda s: (2,)),
    "compass": (torch.float32, lambda s: (1,)),
    "elevation": (torch.float32, lambda s: (1,)),
    "objectgoal": (torch.int64, lambda s: (1,)),
}


def gae(
    rewards: Tensor, values: Tensor, dones: Tensor, next_value: Tensor, gamma: float, lam: float
) -> tuple[Tensor, Tensor]:
    """Advantages and returns (T, N) of rewards, values, dones (T, N) and the bootstrap value
    (N,) of the state after the last step. An episode's end cuts both the bootstrap and the
    advantage trace (time-limit ends are treated as terminal, as habitat does)."""
    t_len = rewards.shape[0]
    adv = torch.zeros_like(rewards)
    last = torch.zeros_like(next_value)
    for t in range(t_len - 1, -1, -1):
        cont = 1.0 - dones[t].to(rewards.dtype)
        v_next = next_value if t == t_len - 1 else values[t + 1]
        delta = rewards[t] + gamma * v_next * cont - values[t]
        last = delta + gamma * lam * cont * last
        adv[t] = last
    return adv, adv + values


class RolloutStorage:
    """Preallocated tensors of one rollout; `insert` one step, `view` the filled part."""

    def __init__(
        self,
        t_len: int,
        n: int,
        hidden: Tensor,
        image_size: int,
        feature_size: int | None,
        obs_keys: tuple[str, ...],
        num_actions: int,
        with_bc_logits: bool,
        device: torch.device | str = "cpu",
    ):
        self.t_len, self.n, self.t = t_len, n, 0
        self.device = torch.device(device)

        def z(*shape, dtype=torch.float32):
            return torch.zeros(t_len, n, *shape, dtype=dtype, device=self.device)

        self.hidden0 = hidden.to(self.device, copy=True)  # GRU state before step 0
        self.features = z(feature_size) if feature_size else None
        self.obs = (
            {}
            if feature_size
            else {k: z(*OBS_SPECS[k][1](image_size), dtype=OBS_SPECS[k][0]) for k in obs_keys}
        )
        self.prev_actions = z(dtype=torch.int64)
        self.masks = z()
        self.actions = z(dtype=torch.int64)
        self.logprobs = z()
        self.values = z()
        self.rewards = z()
        self.dones = z(dtype=torch.bool)
        self.bc_logits = z(num_actions) if with_bc_logits else None

    def start(self, hidden: Tensor) -> None:
        """Begin a new rollout from this recurrent state."""
        self.t = 0
        self.hidden0.copy_(hidden)

    def insert(self, step: dict[str, Tensor]) -> None:
        """Store one step; keys as the attributes (and `features` or the observation keys)."""
        t = self.t
        for key, value in step.items():
            target = self.obs[key] if key in self.obs else getattr(self, key)
            if target is not None:
                target[t].copy_(value)
        self.t += 1

    def subset(self, envs: Tensor) -> RolloutStorage:
        """A copy holding only the envs `envs` (their first `t` steps), e.g. to split one
        rollout between workers in a test of DD-PPO's gradient average."""
        out = copy.copy(self)
        out.n = len(envs)
        for key, value in vars(self).items():
            if isinstance(value, Tensor):
                setattr(out, key, value[:, envs].clone())
        out.obs = {k: v[:, envs].clone() for k, v in self.obs.items()}
        return out

    def full(self) -> bool:
        """All T steps stored."""
        return self.t >= self.t_len
