"""Visual encoders: ResNets with GroupNorm (the OVRL / PIRLNav layout) and a small CPU CNN.

Every encoder takes frames channels-first, (B, C, H, W), RGB as uint8 or as floats in [0, 1]
and depth as floats in [0, 1], normalises them itself, and returns flat features (B, D) with
D = `output_size`.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from pirlnav.policy.config import PolicyConfig

# Per-channel RGB statistics the OVRL encoder was pretrained with (DINO's ImageNet normalisation).
# The public code normalises with running statistics instead; fixed constants need no buffers
# synchronised across DD-PPO workers and keep a pretrained encoder's input distribution.
RGB_MEAN = (0.485, 0.456, 0.406)
RGB_STD = (0.229, 0.224, 0.225)


def _conv3x3(cin: int, cout: int, stride: int = 1) -> nn.Conv2d:
    """A bias-free 3x3 convolution with padding 1."""
    return nn.Conv2d(cin, cout, kernel_size=3, stride=stride, padding=1, bias=False)


class BasicBlock(nn.Module):
    """The two-conv residual block of ResNet-18/34, with GroupNorm."""

    expansion = 1

    def __init__(
        self,
        inplanes: int,
        planes: int,
        ngroups: int,
        stride: int = 1,
        downsample: nn.Module | None = None,
    ) -> None:
        super().__init__()
        self.conv1 = _conv3x3(inplanes, planes, stride)
        self.bn1 = nn.GroupNorm(ngroups, planes)
        self.conv2 = _conv3x3(planes, planes)
        self.bn2 = nn.GroupNorm(ngroups, planes)
        self.relu = nn.ReLU(inplace=True)
        self.downsample = downsample

    def last_norm(self) -> nn.GroupNorm:
        """The norm closing the residual branch (zero-initialised, as OVRL does)."""
        return self.bn2

    def forward(self, x: Tensor) -> Tensor:
        """Residual branch plus (possibly downsampled) identity, then ReLU."""
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        identity = x if self.downsample is None else self.downsample(x)
        return self.relu(out + identity)


class Bottleneck(nn.Module):
    """The 1x1-3x3-1x1 residual block of ResNet-50, with GroupNorm."""

    expansion = 4

    def __init__(
        self,
        inplanes: int,
        planes: int,
        ngroups: int,
        stride: int = 1,
        downsample: nn.Module | None = None,
    ) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(inplanes, planes, kernel_size=1, bias=False)
        self.bn1 = nn.GroupNorm(ngroups, planes)
        self.conv2 = _conv3x3(planes, planes, stride)
        self.bn2 = nn.GroupNorm(ngroups, planes)
        self.conv3 = nn.Conv2d(planes, planes * 4, kernel_size=1, bias=False)
        self.bn3 = nn.GroupNorm(ngroups, planes * 4)
        self.relu = nn.ReLU(inplace=True)
        self.downsample = downsample

    def last_norm(self) -> nn.GroupNorm:
        """The norm closing the residual branch (zero-initialised, as OVRL does)."""
        return self.bn3

    def forward(self, x: Tensor) -> Tensor:
        """Residual branch plus (possibly downsampled) identity, then ReLU."""
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.relu(self.bn2(self.conv2(out)))
        out = self.bn3(self.conv3(out))
        identity = x if self.downsample is None else self.downsample(x)
        return self.relu(out + identity)


class ResNetGN(nn.Module):
    """A ResNet trunk with GroupNorm: 7x7/2 stem, max-pool, four stages; output stride 32.

    Module names follow OVRL's `resnet_gn.py` (torchvision's: `conv1`, `bn1`, `layer1.0.conv1`,
    `layer1.0.downsample.0`, ...) so that OVRL checkpoints load by name.
    """

    def __init__(
        self,
        in_channels: int,
        base_planes: int,
        ngroups: int,
        block: type[BasicBlock] | type[Bottleneck],
        layers: list[int],
    ) -> None:
        super().__init__()
        self.inplanes = base_planes
        self.conv1 = nn.Conv2d(in_channels, base_planes, 7, stride=2, padding=3, bias=False)
        self.bn1 = nn.GroupNorm(ngroups, base_planes)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(kernel_size=3, stride=2, padding=1)
        self.layer1 = self._make_layer(block, ngroups, base_planes, layers[0])
        self.layer2 = self._make_layer(block, ngroups, base_planes * 2, layers[1], stride=2)
        self.layer3 = self._make_layer(block, ngroups, base_planes * 4, layers[2], stride=2)
        self.layer4 = self._make_layer(block, ngroups, base_planes * 8, layers[3], stride=2)
        self.final_channels = self.inplanes
        self.final_stride = 32

    def _make_layer(
        self,
        block: type[BasicBlock] | type[Bottleneck],
        ngroups: int,
        planes: int,
        blocks: int,
        stride: int = 1,
    ) -> nn.Sequential:
        """One stage: a (possibly strided, projected) first block, then `blocks - 1` more."""
        out = planes * block.expansion
        downsample = None
        if stride != 1 or self.inplanes != out:
            downsample = nn.Sequential(
                nn.Conv2d(self.inplanes, out, kernel_size=1, stride=stride, bias=False),
                nn.GroupNorm(ngroups, out),
            )
        layers = [block(self.inplanes, planes, ngroups, stride, downsample)]
        self.inplanes = out
        layers += [block(out, planes, ngroups) for _ in range(1, blocks)]
        return nn.Sequential(*layers)

    def forward(self, x: Tensor) -> Tensor:
        """(B, C, H, W) -> (B, final_channels, H / 32, W / 32)."""
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        return self.layer4(self.layer3(self.layer2(self.layer1(x))))


def resnet50_gn(in_channels: int, base_planes: int, ngroups: int) -> ResNetGN:
    """ResNet-50 layout (bottlenecks 3-4-6-3); 1024 output channels at 32 base planes."""
    return ResNetGN(in_channels, base_planes, ngroups, Bottleneck, [3, 4, 6, 3])


def resnet18_gn(in_channels: int, base_planes: int, ngroups: int) -> ResNetGN:
    """ResNet-18 layout (basic blocks 2-2-2-2); 8 x base_planes output channels."""
    return ResNetGN(in_channels, base_planes, ngroups, BasicBlock, [2, 2, 2, 2])


class VisualEncoder(nn.Module):
    """Common input handling: resize to the configured size and normalise."""

    output_size: int

    def __init__(self, cfg: PolicyConfig) -> None:
        super().__init__()
        self.image_size = cfg.image_size
        mean = torch.tensor(RGB_MEAN + (0.5,) * cfg.use_depth).view(1, -1, 1, 1)
        std = torch.tensor(RGB_STD + (0.5,) * cfg.use_depth).view(1, -1, 1, 1)
        # Not persistent: constants, so they stay out of checkpoints. (x - mean) / std is done
        # as one fused x * scale + shift; uint8 frames use a scale that also divides by 255.
        self.register_buffer("scale", 1.0 / std, persistent=False)
        self.register_buffer("scale_u8", 1.0 / (255.0 * std), persistent=False)
        self.register_buffer("shift", -mean / std, persistent=False)
        # The RGB constants once per pixel of a model-size frame (S, S, 3), for `prepare` on
        # frames laid out as the simulator gives them.
        per_pixel = (cfg.image_size, cfg.image_size, 3)
        scale_hwc = self.scale_u8[0, :3, 0, 0].expand(per_pixel).contiguous()
        shift_hwc = self.shift[0, :3, 0, 0].expand(per_pixel).contiguous()
        self.register_buffer("scale_u8_hwc", scale_hwc, persistent=False)
        self.register_buffer("shift_hwc", shift_hwc, persistent=False)

    def prepare(self, x: Tensor) -> Tensor:
        """uint8 frames, or floats in [0, 1], (B, C, H, W) -> normalised float (B, C, S, S).

        uint8 RGB frames at the model's size that are the channels-first view of (B, S, S, 3)
        frames, as the simulator gives them, are normalised in that layout: the same numbers
        in the same (channels-last) layout as below, about 4x faster on CPUs, because on the
        view the elementwise loops run over 3 channels at a time."""
        s = self.image_size
        if x.dtype == torch.uint8 and x.shape[1:] == (3, s, s):
            hwc = x.permute(0, 2, 3, 1)
            if hwc.is_contiguous():
                normalised = torch.addcmul(self.shift_hwc, hwc.float(), self.scale_u8_hwc)
                return normalised.permute(0, 3, 1, 2)
        if x.dtype == torch.uint8:
            x, scale = x.float(), self.scale_u8
        elif x.is_floating_point():
            scale = self.scale
        else:
            raise TypeError(f"visual encoder expects uint8 or float frames, got {x.dtype}")
        x = fit_image(x, self.image_size)
        return torch.addcmul(self.shift.to(x.dtype), x, scale.to(x.dtype))

    def encode(self, x: Tensor) -> Tensor:
        """Already prepared (resized, normalised) frames (B, C, S, S) -> features (B, D)."""
        raise NotImplementedError

    def forward(self, x: Tensor) -> Tensor:
        """Frames (B, C, H, W), uint8 or floats in [0, 1] -> features (B, output_size)."""
        return self.encode(self.prepare(x))


def fit_image(x: Tensor, size: int) -> Tensor:
    """Resize the shortest edge to `size` and centre-crop to size x size (REFERENCE.md RGB row)."""
    h, w = x.shape[-2:]
    if (h, w) == (size, size):
        return x
    scale = size / min(h, w)
    nh, nw = max(size, round(h * scale)), max(size, round(w * scale))
    x = F.interpolate(x, size=(nh, nw), mode="bilinear", align_corners=False, antialias=scale < 1)
    top, left = (nh - size) // 2, (nw - size) // 2
    return x[..., top : top + size, left : left + size]


class ResNetEncoder(VisualEncoder):
    """ResNet-GN trunk -> 3x3 conv to `compressed_size / spatial^2` channels -> flat features.

    At 256 px the paper's ResNet-50-GN gives 1024 x 8 x 8, compressed to 32 x 8 x 8 = 2048
    (REFERENCE.md "Policy"; public code `VisualEncoder`).
    """

    def __init__(self, cfg: PolicyConfig) -> None:
        super().__init__(cfg)
        make = resnet50_gn if cfg.encoder == "resnet50_gn" else resnet18_gn
        self.backbone = make(cfg.in_channels, cfg.base_planes, cfg.groups)
        spatial = cfg.image_size // self.backbone.final_stride
        channels = max(1, round(cfg.compressed_size / spatial**2))
        self.compression = nn.Sequential(
            nn.Conv2d(self.backbone.final_channels, channels, 3, padding=1, bias=False),
            nn.GroupNorm(1, channels),
            nn.ReLU(inplace=True),
        )
        self.output_shape = (channels, spatial, spatial)
        self.output_size = channels * spatial * spatial

    def encode(self, x: Tensor) -> Tensor:
        """Prepared frames (B, C, S, S) -> features (B, output_size)."""
        return self.compression(self.backbone(x)).flatten(1)


CNN_NORM_GROUPS = 8
"""GroupNorm groups of the `cnn` encoder's optional norms (PolicyConfig.cnn_norm)."""


class SimpleCNN(VisualEncoder):
    """A patchify stem (k x k conv, stride k) then stride-2 3x3 convs, ReLUs, flattened.

    Sized for CPUs: a strided stem keeps the costly full-resolution layers out (on 2 cores it
    trains about twice as fast as a stride-2 5x5 first layer at equal output size).
    """

    def __init__(self, cfg: PolicyConfig) -> None:
        super().__init__(cfg)
        k = cfg.cnn_stem
        cin, c0 = cfg.in_channels, cfg.cnn_channels[0]

        def block(conv: nn.Conv2d) -> list[nn.Module]:
            norm = [nn.GroupNorm(CNN_NORM_GROUPS, conv.out_channels)] if cfg.cnn_norm else []
            return [conv, *norm, nn.ReLU(inplace=True)]

        layers = block(nn.Conv2d(cin, c0, k, stride=k))
        for cout in cfg.cnn_channels[1:]:
            layers += block(nn.Conv2d(c0, cout, 3, stride=2, padding=1))
            c0 = cout
        self.backbone = nn.Sequential(*layers)
        spatial = cfg.image_size // k >> (len(cfg.cnn_channels) - 1)
        self.output_shape = (c0, spatial, spatial)
        self.output_size = c0 * spatial * spatial

    def encode(self, x: Tensor) -> Tensor:
        """Prepared frames (B, C, S, S) -> features (B, output_size)."""
        return self.backbone(x).flatten(1)


def make_encoder(cfg: PolicyConfig) -> VisualEncoder:
    """The visual encoder `cfg.encoder` names."""
    if cfg.encoder == "cnn":
        return SimpleCNN(cfg)
    return ResNetEncoder(cfg)


@torch.no_grad()
def init_encoder(encoder: VisualEncoder, generator: torch.Generator) -> None:
    """OVRL's initialisation: convs N(0, 2/(k*k*out)), norms 1/0, residual-closing norms 0."""
    for m in encoder.modules():
        if isinstance(m, nn.Conv2d):
            n = m.kernel_size[0] * m.kernel_size[1] * m.out_channels
            m.weight.normal_(0.0, math.sqrt(2.0 / n), generator=generator)
            if m.bias is not None:
                m.bias.zero_()
        elif isinstance(m, nn.GroupNorm):
            m.weight.fill_(1.0)
            m.bias.zero_()
    for m in encoder.modules():
        if isinstance(m, (BasicBlock, Bottleneck)):
            m.last_norm().weight.zero_()
