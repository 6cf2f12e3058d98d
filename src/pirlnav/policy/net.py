"""The recurrent ObjectNav actor-critic (REFERENCE.md "Policy"; public `ObjectNavILMAEPolicy`).

    encoder(rgb[, depth]) -> Linear(., 512) + ReLU ─┐
    gps -> Linear(2, 32)                            │
    compass -> [cos, sin] -> Linear(2, 32)          ├─ concat -> GRU -> actor Linear(hidden, 6)
    objectgoal -> Embedding(6, 32)                  │                 critic Linear(hidden, 1)
    previous action -> Embedding(7, 32) ────────────┤
    [elevation, raw metres, with cfg.elevation] ────┘

Conventions. Observations are a dict of tensors: `rgb` uint8 (..., H, W, 3), `depth` float
(..., H, W, 1), `gps` float (..., 2), `compass` float (..., 1) radians, `elevation` float
(..., 1) metres above the start (read only with `cfg.elevation`), `objectgoal` int (..., 1).
`prev_actions` holds the action taken at the previous step (0..5; any value at an episode
start); `masks` is 0 where a step starts an episode and 1 elsewhere. A zero mask resets
the GRU state and selects the "episode start" previous-action embedding (index 0, else
action + 1). Hidden states are (rnn_layers, N, hidden_size).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import torch
from torch import Tensor, nn

from pirlnav.policy.augment import augment
from pirlnav.policy.config import PolicyConfig
from pirlnav.policy.encoders import fit_image, init_encoder, make_encoder
from pirlnav.policy.fused_augment import augment_frames, can_fuse
from pirlnav.policy.gru import gru_loop

OBS_KEYS = ("rgb", "depth", "gps", "compass", "elevation", "objectgoal")
OBS_DTYPES = {
    "rgb": torch.uint8,
    "depth": torch.float32,
    "gps": torch.float32,
    "compass": torch.float32,
    "elevation": torch.float32,
    "objectgoal": torch.int64,
}
"""The tensor dtype of each observation key the policy reads (RGB stays uint8: 4x less to copy)."""
PARAMETER_GROUPS = ("visual_encoder", "embeddings", "rnn", "actor", "critic")


def obs_to_tensors(
    obs: Mapping[str, np.ndarray], device: torch.device | str = "cpu"
) -> dict[str, Tensor]:
    """The env's numpy observations as tensors on `device` (RGB stays uint8: 4x less to copy)."""
    out = {}
    for key, dtype in OBS_DTYPES.items():
        if key in obs:
            t = torch.as_tensor(np.ascontiguousarray(obs[key]))
            out[key] = t.to(device=device, dtype=dtype, non_blocking=True)
    return out


def _linear_init(m: nn.Linear, generator: torch.Generator) -> None:
    """torch's default Linear init (Kaiming-uniform weight, fan-in bias), from `generator`."""
    nn.init.kaiming_uniform_(m.weight, a=math.sqrt(5), generator=generator)
    bound = 1.0 / math.sqrt(m.in_features)
    nn.init.uniform_(m.bias, -bound, bound, generator=generator)


def obs_keys_of(cfg: PolicyConfig) -> tuple[str, ...]:
    """The observation keys a policy of `cfg` reads (depth only when `cfg.use_depth`,
    elevation only when `cfg.elevation`)."""
    unread = {"depth": not cfg.use_depth, "elevation": not cfg.elevation}
    return tuple(k for k in OBS_KEYS if not unread.get(k, False))


class ObjectNavPolicy(nn.Module):
    """PIRLNav's policy network at any `PolicyConfig` size; see the module doc for the API."""

    def __init__(
        self, cfg: PolicyConfig, generator: torch.Generator | None = None, initialise: bool = True
    ) -> None:
        """Build the network for `cfg`, its weights drawn from `generator` (seed 0 when None);
        `initialise=False` skips that, for weights about to be loaded (the orthogonal init of
        the paper's 2x2048 GRU takes seconds)."""
        super().__init__()
        self.cfg = cfg
        e = cfg.embed_size
        self.visual_encoder = make_encoder(cfg)
        self.visual_fc = nn.Sequential(
            nn.Linear(self.visual_encoder.output_size, cfg.visual_size), nn.ReLU(inplace=True)
        )
        self.gps_embedding = nn.Linear(2, e)
        self.compass_embedding = nn.Linear(2, e)
        self.goal_embedding = nn.Embedding(cfg.num_goals, e)
        self.prev_action_embedding = nn.Embedding(cfg.num_actions + 1, e)
        # elevation, when read, is one raw GRU input: the GRU trains in every RL recipe, while
        # the embeddings stay frozen (the paper's), so RL can learn to use it
        self.rnn_input_size = cfg.visual_size + 4 * e + int(cfg.elevation)
        self.rnn = nn.GRU(self.rnn_input_size, cfg.hidden_size, cfg.rnn_layers)
        self.actor = nn.Linear(cfg.hidden_size, cfg.num_actions)
        self.critic = nn.Linear(cfg.hidden_size, 1)
        self.distance_head = nn.Linear(cfg.hidden_size, 1) if cfg.distance_head else None
        if initialise:
            self.reset_parameters(generator or torch.Generator().manual_seed(0))

    @torch.no_grad()
    def reset_parameters(self, generator: torch.Generator) -> None:
        """Initialise every weight from `generator`, as habitat / OVRL / PIRLNav do."""
        init_encoder(self.visual_encoder, generator)
        for m in (self.visual_fc[0], self.gps_embedding, self.compass_embedding):
            _linear_init(m, generator)
        for m in (self.goal_embedding, self.prev_action_embedding):
            nn.init.normal_(m.weight, generator=generator)
        for name, p in self.rnn.named_parameters():  # habitat RNNStateEncoder
            if "weight" in name:
                nn.init.orthogonal_(p, generator=generator)
            else:
                p.zero_()
        nn.init.orthogonal_(self.actor.weight, gain=0.01, generator=generator)  # CategoricalNet
        self.actor.bias.zero_()
        nn.init.orthogonal_(self.critic.weight, generator=generator)  # CriticHead
        self.critic.bias.zero_()
        if self.distance_head is not None:  # last: the other weights are drawn as without it
            nn.init.orthogonal_(self.distance_head.weight, gain=0.01, generator=generator)
            self.distance_head.bias.zero_()

    @torch.no_grad()
    def init_critic_near_zero(
        self, std: float = 1e-3, generator: torch.Generator | None = None
    ) -> None:
        """Critic weights ~ N(0, std^2), bias 0, before RL critic learning (REFERENCE.md "RL
        finetuning", phase 1); std = 0 gives VPT's exactly-zero critic."""
        g = torch.Generator().manual_seed(0) if generator is None else generator
        if std > 0:
            w = torch.randn(self.critic.weight.shape, generator=g, device=g.device) * std
            self.critic.weight.copy_(w)
        else:
            self.critic.weight.zero_()
        self.critic.bias.zero_()

    @property
    def obs_keys(self) -> tuple[str, ...]:
        """The observation keys this policy reads (`obs_keys_of` its config)."""
        return obs_keys_of(self.cfg)

    @property
    def device(self) -> torch.device:
        """The device the weights are on."""
        return self.critic.weight.device

    def initial_hidden(self, n: int, device: torch.device | str | None = None) -> Tensor:
        """Zero GRU state for `n` environments, (rnn_layers, n, hidden_size)."""
        device = self.device if device is None else device
        return torch.zeros(self.cfg.rnn_layers, n, self.cfg.hidden_size, device=device)

    def parameter_groups(self) -> dict[str, list[nn.Parameter]]:
        """Parameters by role, for finetune recipes: visual encoder (with its fc), embeddings
        (GPS, compass, goal, previous action), rnn, actor and critic. They partition the model."""
        mods: dict[str, list[nn.Module]] = {
            "visual_encoder": [self.visual_encoder, self.visual_fc],
            "embeddings": [
                self.gps_embedding,
                self.compass_embedding,
                self.goal_embedding,
                self.prev_action_embedding,
            ],
            "rnn": [self.rnn],
            "actor": [self.actor],
            "critic": [self.critic],
        }
        return {k: [p for m in ms for p in m.parameters()] for k, ms in mods.items()}

    def visual_features(
        self, obs: Mapping[str, Tensor], generator: torch.Generator | None = None
    ) -> Tensor:
        """Encoder + visual fc on flat frames (B, H, W, C) -> (B, visual_size).

        With a generator and `cfg.augment`, RGB (and depth, shifted alike) is augmented first:
        by one numba pass straight into the encoder's input for uint8 CPU frames at the model's
        resolution (`fused_augment`), else by the torch ops of `augment` (the same draws).
        """
        enc = self.visual_encoder
        depth = obs["depth"] if self.cfg.use_depth else None
        fuse = generator is not None and self.cfg.augment
        if fuse and can_fuse(obs["rgb"], enc.image_size, depth):
            # channels_last: oneDNN's convolutions (backward most) are faster on NHWC on CPUs.
            x = augment_frames(
                obs["rgb"],
                generator,
                self.cfg.jitter,
                self.cfg.shift_pad_px,
                enc.scale,
                enc.shift,
                depth,
                channels_last=True,
            )
            return self.visual_fc(enc.encode(x))
        x = obs["rgb"].permute(0, 3, 1, 2)
        if self.cfg.use_depth:
            x = x.float().div_(255.0) if x.dtype == torch.uint8 else x
            x = torch.cat([x, obs["depth"].permute(0, 3, 1, 2).to(x.dtype)], 1)
        if generator is not None and self.cfg.augment:
            # Planar (NCHW) layout first: the per-pixel colour maths reduces over channels,
            # which is slower on the channels-last view the (N, H, W, C) frames give.
            x = x.contiguous()
            x = x.float().div_(255.0) if x.dtype == torch.uint8 else x
            # Resize first, as the public code does, so the pad is in model-resolution pixels.
            x = fit_image(x, self.cfg.image_size)
            x = augment(x, generator, self.cfg.jitter, self.cfg.shift_pad_px)
        return self.visual_fc(enc(x))

    def embed(
        self,
        obs: Mapping[str, Tensor],
        prev_actions: Tensor,
        masks: Tensor,
        generator: torch.Generator | None = None,
    ) -> Tensor:
        """GRU inputs (B, rnn_input_size) from flat observations, previous actions and masks."""
        compass = obs["compass"].reshape(-1, 1).float()
        start = masks.reshape(-1) == 0
        prev = torch.where(start, 0, prev_actions.reshape(-1).long() + 1)
        return torch.cat(
            [
                self.visual_features(obs, generator),
                self.gps_embedding(obs["gps"].reshape(-1, 2).float()),
                self.compass_embedding(torch.cat([compass.cos(), compass.sin()], 1)),
                self.goal_embedding(obs["objectgoal"].reshape(-1).long()),
                self.prev_action_embedding(prev),
                *([obs["elevation"].reshape(-1, 1).float()] if self.cfg.elevation else []),
            ],
            1,
        )

    def run_rnn(
        self, x: Tensor, masks: Tensor, hidden: Tensor, impl: str = "auto"
    ) -> tuple[Tensor, Tensor]:
        """GRU over time, x (T, N, F), masks (T, N), hidden (L, N, H) -> outputs (T, N, H), state.

        The state is zeroed where masks == 0. `impl`: "loop" steps a hand-written GRU with the
        resets inside its loop and a hand-written backward (fastest on CPUs: no per-step
        autograd nodes); "torch" runs nn.GRU (cuDNN on GPUs) over whole chunks between the steps
        where any env resets, as habitat's RNNStateEncoder; "auto" is "loop" on CPU.
        """
        if impl == "loop" or (impl == "auto" and x.device.type == "cpu"):
            return gru_loop(self.rnn, x, masks, hidden)
        if impl not in ("torch", "auto"):
            raise ValueError(f"unknown rnn impl {impl!r}: expected auto, loop or torch")
        t_len = x.shape[0]
        resets = (masks[1:] == 0).any(1).nonzero().view(-1) + 1
        bounds = [0, *resets.tolist(), t_len]
        outs = []
        for s, e in zip(bounds[:-1], bounds[1:], strict=True):
            hidden = hidden * masks[s].view(1, -1, 1).to(hidden.dtype)
            out, hidden = self.rnn(x[s:e], hidden)
            outs.append(out)
        return torch.cat(outs, 0) if len(outs) > 1 else outs[0], hidden

    def forward_sequence(
        self,
        obs: Mapping[str, Tensor],
        prev_actions: Tensor,
        masks: Tensor,
        hidden: Tensor,
        generator: torch.Generator | None = None,
    ) -> tuple[Tensor, Tensor, Tensor]:
        """A rollout: obs with leading (T, N), prev_actions and masks (T, N), hidden (L, N, H)
        -> logits (T, N, A), values (T, N, 1), final hidden. Frames are encoded in one batch."""
        return self.heads(self.embed_sequence(obs, prev_actions, masks, generator), masks, hidden)

    def embed_sequence(
        self,
        obs: Mapping[str, Tensor],
        prev_actions: Tensor,
        masks: Tensor,
        generator: torch.Generator | None = None,
    ) -> Tensor:
        """GRU inputs (T, N, rnn_input_size) of a rollout, the frames encoded in one batch; the
        first `cfg.visual_size` features are the visual ones (`embed`'s order)."""
        t_len, n = masks.shape
        flat = {k: v.reshape(t_len * n, *v.shape[2:]) for k, v in obs.items() if k in OBS_KEYS}
        return self.embed(flat, prev_actions, masks, generator).view(t_len, n, -1)

    def heads(self, x: Tensor, masks: Tensor, hidden: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """GRU inputs x (T, N, F) -> logits (T, N, A), values (T, N, 1), final hidden (what
        follows `embed`; RL reuses stored inputs through it when the encoder is frozen)."""
        logits, values, hidden, _ = self.heads_and_state(x, masks, hidden)
        return logits, values, hidden

    def heads_and_state(
        self, x: Tensor, masks: Tensor, hidden: Tensor
    ) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """`heads`, and the GRU outputs (T, N, H) the heads read (for `goal_distance`)."""
        out, hidden = self.run_rnn(x, masks, hidden)
        return self.actor(out), self.critic(out), hidden, out

    def goal_distance(self, state: Tensor) -> Tensor:
        """The distance head's estimate of log(1 + geodesic distance to the goal, m) from GRU
        outputs (..., H) -> (...); needs `cfg.distance_head`."""
        if self.distance_head is None:
            raise ValueError("this policy has no distance head (policy distance_head=True)")
        return self.distance_head(state)[..., 0]

    def forward(
        self,
        obs: Mapping[str, Tensor],
        prev_actions: Tensor,
        masks: Tensor,
        hidden: Tensor,
        generator: torch.Generator | None = None,
    ) -> tuple[Tensor, Tensor, Tensor]:
        """One step: obs with leading (N,), prev_actions and masks (N,), hidden (L, N, H)
        -> logits (N, A), values (N, 1), new hidden."""
        one = {k: v.unsqueeze(0) for k, v in obs.items() if k in OBS_KEYS}
        logits, values, hidden = self.forward_sequence(
            one, prev_actions.reshape(1, -1), masks.reshape(1, -1), hidden, generator
        )
        return logits[0], values[0], hidden


def load_policy_weights(policy: ObjectNavPolicy, weights: Mapping) -> None:
    """Load `weights` into `policy`, every one of them, and all the policy has, except that a
    distance head the weights lack keeps its fresh initialisation (a BC without the head,
    continued with its loss, as DAgger does with `distance_aux`)."""
    fresh = {k for k in policy.state_dict() if k.startswith("distance_head.")} - set(weights)
    result = policy.load_state_dict(weights, strict=not fresh)
    if fresh and (result.unexpected_keys or set(result.missing_keys) - fresh):
        raise ValueError(
            f"policy weights do not match: missing {result.missing_keys}, "
            f"unexpected {result.unexpected_keys}"
        )


def policy_from_state(state: Mapping) -> ObjectNavPolicy:
    """The policy a checkpoint state holds (its `policy_config` and `policy` weights)."""
    policy = ObjectNavPolicy(PolicyConfig(**state["policy_config"]), initialise=False)
    policy.load_state_dict(state["policy"])  # strict: every weight comes from the state
    return policy


@torch.no_grad()
def with_elevation(policy: ObjectNavPolicy) -> ObjectNavPolicy:
    """A copy of `policy` that also reads `elevation`, acting exactly as `policy` does: the
    GRU's first layer gains a zero-initialised input column for it, which RL then trains.
    `policy` itself when it reads elevation already."""
    if policy.cfg.elevation:
        return policy
    out = ObjectNavPolicy(replace(policy.cfg, elevation=True), initialise=False)
    state = dict(policy.state_dict())
    w = state["rnn.weight_ih_l0"]
    state["rnn.weight_ih_l0"] = torch.cat([w, w.new_zeros(len(w), 1)], 1)
    out.load_state_dict(state)
    return out.to(policy.device)


@dataclass
class EncoderLoadReport:
    """What `load_pretrained_encoder` did: keys loaded, left at init, ignored, or misshapen."""

    path: str
    loaded: list[str] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)
    unexpected: list[str] = field(default_factory=list)
    mismatched: list[str] = field(default_factory=list)

    def summary(self) -> str:
        """One line for the log."""
        return (
            f"{self.path}: loaded {len(self.loaded)} encoder tensors, {len(self.missing)} "
            f"missing, {len(self.unexpected)} unexpected, {len(self.mismatched)} misshapen"
        )


# Wrappers a checkpoint's keys may carry: DDP's `module.`, a habitat policy's `net.` and
# `visual_encoder.`. OVRL's DINO teacher names the trunk `backbone.` (like our encoder).
_STRIP_PREFIXES = ("module.", "net.", "visual_encoder.")


def _normalise_key(key: str) -> str:
    """A checkpoint key renamed to our encoder's `backbone.` / `compression.` namespace."""
    changed = True
    while changed:
        changed = False
        for p in _STRIP_PREFIXES:
            if key.startswith(p):
                key, changed = key[len(p) :], True
    if not key.startswith(("backbone.", "compression.")):
        key = "backbone." + key
    return key


def load_pretrained_encoder(policy: ObjectNavPolicy, path: str | Path) -> EncoderLoadReport:
    """Load an OVRL-style checkpoint (state dict under `teacher`, `state_dict` or `model`, keys
    maybe prefixed `module.` / `backbone.`) onto the policy's visual encoder, by name and shape.

    Raises ValueError naming the file when it cannot be read or no tensor matches.
    """
    path = Path(path)
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # missing, truncated, not a torch file, or pickled code
        raise ValueError(f"{path}: cannot read encoder checkpoint ({type(e).__name__}: {e})") from e
    state = ckpt
    if isinstance(ckpt, Mapping):
        for key in ("teacher", "state_dict", "model"):
            if isinstance(ckpt.get(key), Mapping):
                state = ckpt[key]
                break
    if not isinstance(state, Mapping):
        raise ValueError(f"{path}: encoder checkpoint holds {type(state).__name__}, not a dict")
    target = policy.visual_encoder.state_dict()
    report = EncoderLoadReport(str(path))
    matched: dict[str, Tensor] = {}
    for key, value in state.items():
        if not isinstance(value, Tensor):
            continue
        name = _normalise_key(str(key))
        if name not in target:
            report.unexpected.append(str(key))
        elif target[name].shape != value.shape:
            report.mismatched.append(
                f"{name}: {tuple(value.shape)} in file, {tuple(target[name].shape)} in model"
            )
        else:
            matched[name] = value
    if not matched:
        raise ValueError(
            f"{path}: no tensor matches the policy's visual encoder "
            f"({len(report.unexpected)} unexpected keys, "
            f"{len(report.mismatched)} misshapen)"
        )
    policy.visual_encoder.load_state_dict(matched, strict=False)
    report.loaded = sorted(matched)
    report.missing = sorted(set(target) - set(matched))
    return report
