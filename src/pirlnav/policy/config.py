"""Policy configuration: one dataclass for every network size, and named presets.

`paper()` is PIRLNav's network (REFERENCE.md "Policy"); `tiny()` and `small()` are the same
inputs and heads with a few-layer CNN and a narrower GRU, sized to train on a laptop CPU.
"""

from __future__ import annotations

import ast
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from types import MappingProxyType

ENCODERS = ("resnet50_gn", "resnet18_gn", "cnn")


@dataclass
class PolicyConfig:
    """The recurrent actor-critic: visual encoder, embeddings, GRU and heads."""

    encoder: str = "resnet50_gn"
    """Visual encoder kind: `resnet50_gn`, `resnet18_gn` (ResNets with GroupNorm) or `cnn`."""
    base_planes: int = 32
    """ResNet width of the first stage (REFERENCE.md: 32)."""
    groups: int = 16
    """GroupNorm groups in the ResNet (REFERENCE.md: 16, the public code's base_planes // 2)."""
    cnn_channels: tuple[int, ...] = (16, 32, 64)
    """`cnn` only: output channels of the stem conv, then of each stride-2 3x3 conv."""
    cnn_stem: int = 4
    """`cnn` only: kernel size and stride of the first (patchify) conv."""
    cnn_norm: bool = False
    """`cnn` only: GroupNorm (8 groups) after every conv, as the paper's ResNet has. Without
    it BC stalled at the majority action on 2 of 4 seeds of `tiny` (seed 0, the default, does
    not) and with a wider encoder; off by default because the one quickstart with it ran 31.4
    min and gave 31.5% (docs/agent-v1.md)."""
    image_size: int = 256
    """Square input resolution; other frame sizes are resized and centre-cropped to it."""
    use_depth: bool = False
    """Feed depth as a fourth encoder channel (PIRLNav uses RGB only, REFERENCE.md)."""
    elevation: bool = False
    """Feed the height above the episode's start (the `elevation` sensor, Habitat's 3-D GPS
    axis) to the GRU as one more input. Habitat's ObjectNav GPS is 2-D, so off: a deviation, to
    measure whether RL keeps the stairs when the policy can tell storeys apart (docs/agent-v1.md;
    it does not)."""
    distance_head: bool = False
    """A linear head on the GRU output estimating the geodesic distance to the nearest goal
    (log(1 + metres); `ObjectNavPolicy.goal_distance`), trained by BC's `distance_aux` loss:
    the paper's section-7 guideline of a goal-distance estimator for the last mile. Not in the
    paper's agent; off by default. Its weights are drawn after all others, so the rest of the
    policy initialises as without it."""
    compressed_size: int = 2048
    """ResNets: flat size after the 3x3 compression conv (REFERENCE.md: 32 ch x 8 x 8 = 2048)."""
    visual_size: int = 512
    """Width of the visual fc (Linear + ReLU) after the encoder (REFERENCE.md: 512)."""
    embed_size: int = 32
    """Width of each of the GPS, compass, goal and previous-action embeddings (REFERENCE.md)."""
    rnn_layers: int = 2
    """GRU layers (REFERENCE.md: 2)."""
    hidden_size: int = 2048
    """GRU hidden width (REFERENCE.md: 2048)."""
    num_actions: int = 6
    """Discrete actions, STOP ... LOOK_DOWN (REFERENCE.md)."""
    num_goals: int = 6
    """Goal categories of `objectgoal` (REFERENCE.md)."""
    augment: bool = True
    """Apply colour jitter and random shift to RGB when the caller passes a generator."""
    jitter: tuple[float, float, float, float] = (0.4, 0.4, 0.4, 0.4)
    """Colour jitter strengths: brightness, contrast, saturation, hue (REFERENCE.md)."""
    shift_pad: int = 16
    """Random-shift padding in pixels at 256 px, scaled to `image_size` (REFERENCE.md: 16)."""

    def __post_init__(self) -> None:
        """Reject values the network cannot be built from, with one clear line."""
        if self.encoder not in ENCODERS:
            raise ValueError(f"unknown policy encoder {self.encoder!r}; expected one of {ENCODERS}")
        for name in (
            "base_planes",
            "groups",
            "image_size",
            "compressed_size",
            "visual_size",
            "embed_size",
            "rnn_layers",
            "hidden_size",
            "num_actions",
            "num_goals",
        ):
            if int(getattr(self, name)) <= 0:
                raise ValueError(f"policy {name} must be positive, got {getattr(self, name)}")
        self.cnn_channels = tuple(int(c) for c in self.cnn_channels)
        self.jitter = tuple(float(j) for j in self.jitter)  # type: ignore[assignment]
        if len(self.jitter) != 4 or min(self.jitter) < 0 or self.jitter[3] > 0.5:
            raise ValueError(f"policy jitter must be 4 values >= 0 with hue <= 0.5: {self.jitter}")
        if self.encoder == "cnn":
            if self.cnn_norm and any(c % 8 for c in self.cnn_channels):
                raise ValueError(
                    f"policy cnn_norm needs cnn_channels divisible by 8 (its "
                    f"GroupNorm groups), got {self.cnn_channels}"
                )
            n = len(self.cnn_channels)
            if n == 0 or self.cnn_stem <= 0 or self.image_size % (self.cnn_stem << (n - 1)):
                raise ValueError(
                    f"policy image_size {self.image_size} must be a multiple of "
                    f"cnn_stem x 2^(layers - 1) (cnn_stem {self.cnn_stem}, "
                    f"cnn_channels {self.cnn_channels})"
                )
        else:
            if self.image_size % 32:
                raise ValueError(
                    f"policy image_size must be a multiple of 32 for a ResNet, "
                    f"got {self.image_size}"
                )
            if self.base_planes % self.groups:
                raise ValueError(
                    f"policy groups {self.groups} must divide base_planes {self.base_planes}"
                )
        if self.shift_pad < 0:
            raise ValueError(f"policy shift_pad must be >= 0, got {self.shift_pad}")

    @property
    def shift_pad_px(self) -> int:
        """Random-shift padding at this config's resolution (16 px at 256 scales to 4 at 64)."""
        return round(self.shift_pad * self.image_size / 256)

    @property
    def in_channels(self) -> int:
        """Encoder input channels: RGB, plus depth when used."""
        return 3 + int(self.use_depth)


def paper() -> PolicyConfig:
    """PIRLNav's policy: ResNet-50-GN (32 planes, 16 groups), 256x256 RGB, GRU 2x2048 (~49M)."""
    return PolicyConfig()


def tiny() -> PolicyConfig:
    """A CPU policy: 64x64 RGB, a 4x4/4 stem and two stride-2 3x3 convs (64 x 4 x 4), GRU 1x256.

    Sized to train at >= 5k BC samples/s on 2 CPU cores (bench/policy_throughput.py); a
    512-wide GRU is about 40% slower there.
    """
    return PolicyConfig(
        encoder="cnn", cnn_channels=(16, 32, 64), image_size=64, rnn_layers=1, hidden_size=256
    )


def small() -> PolicyConfig:
    """A larger CPU policy: 128x128 RGB, a 4x4/4 stem and three stride-2 3x3 convs
    (128 x 4 x 4 = 2048, as the paper's), GRU 1x512."""
    return PolicyConfig(
        encoder="cnn", cnn_channels=(16, 32, 64, 128), image_size=128, rnn_layers=1, hidden_size=512
    )


PRESETS: Mapping[str, Callable[[], PolicyConfig]] = MappingProxyType(
    {"paper": paper, "tiny": tiny, "small": small}
)
"""Preset name -> function returning a fresh config (read-only)."""


def preset(name: str, overrides: Mapping[str, object] | None = None) -> PolicyConfig:
    """The named policy preset with `overrides` (field -> value) applied, or a ValueError
    naming the unknown preset or field, or the bad value."""
    try:
        cfg = PRESETS[name]()
    except KeyError:
        raise ValueError(f"unknown policy preset {name!r}; known: {', '.join(PRESETS)}") from None
    if not overrides:
        return cfg
    fields = PolicyConfig.__dataclass_fields__
    unknown = sorted(set(overrides) - set(fields))
    if unknown:
        raise ValueError(f"unknown policy field {unknown[0]!r}; known: {', '.join(fields)}")
    return replace(cfg, **overrides)


def parse_overrides(items: list[str]) -> dict[str, object]:
    """`FIELD=VALUE` strings (Python literals: 96, 512, (32, 64, 128), True) -> a dict;
    a ValueError naming the item that is not one."""
    out: dict[str, object] = {}
    for item in items:
        key, sep, text = item.partition("=")
        try:
            if not sep or not key:
                raise ValueError
            out[key.strip()] = ast.literal_eval(text.strip())
        except (ValueError, SyntaxError):
            raise ValueError(
                f"policy override {item!r}: expected FIELD=VALUE with a Python "
                "literal value, e.g. image_size=96"
            ) from None
    return out
