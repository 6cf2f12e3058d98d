"""Batched image augmentations for BC and RL (REFERENCE.md "Behaviour cloning": colour jitter
(0.4, 0.4, 0.4, 0.4) and random shift, pad 16 at 256 px).

Every function takes a channels-first batch (B, C, H, W), uint8 or float in [0, 1], draws one
set of parameters per image from an explicit `torch.Generator`, and returns the same shape and
dtype. No Python loop over images.

The draws are split from the maths (`jitter_factors`, `shift_offsets`; then
`apply_color_jitter`, `apply_shift`) so that `pirlnav.policy.fused_augment`, one numba pass
from uint8 NHWC frames to the encoder's normalised float NCHW input, can use the very same
parameters; these torch functions are its reference and the path on GPUs.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

_GRAY = (0.299, 0.587, 0.114)  # ITU-R 601 luma, as torchvision's rgb_to_grayscale


def _as_float(x: Tensor) -> tuple[Tensor, bool]:
    """Float copy in [0, 1] of a uint8 or float batch, and whether it was uint8."""
    if x.dtype == torch.uint8:
        return x.float().div_(255.0), True
    return x, False


def _back(x: Tensor, was_uint8: bool) -> Tensor:
    """Undo `_as_float`: round back to uint8 when the input was uint8."""
    return x.mul(255.0).round_().clamp_(0, 255).to(torch.uint8) if was_uint8 else x


def _uniform(n: int, lo: float, hi: float, generator: torch.Generator, like: Tensor) -> Tensor:
    """n draws from U[lo, hi], shaped (n, 1, 1, 1) for broadcasting over images."""
    u = torch.rand(n, generator=generator, device=generator.device, dtype=torch.float32)
    return (lo + (hi - lo) * u).to(like.device, like.dtype).view(n, 1, 1, 1)


def _gray(x: Tensor) -> Tensor:
    """Luma (B, 1, H, W) of RGB (B, 3, H, W)."""
    w = torch.tensor(_GRAY, device=x.device, dtype=x.dtype).view(1, 3, 1, 1)
    return (x * w).sum(1, keepdim=True)


def _hue_parts(x: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """Of RGB (B, 3, H, W): max, max - min, and hue x 6 (in [-1, 5); any value where gray)."""
    r, g, b = x.split(1, 1)
    maxc = x.amax(1, keepdim=True)
    delta = maxc - x.amin(1, keepdim=True)
    # By the largest channel, hue x 6 is r: (g - b) / d, g: 2 + (b - r) / d, b: 4 + (r - g) / d.
    # (Masks and `where`: max-with-indices and gather are many times slower on CPU.)
    diff = torch.where(
        r == maxc,
        g - b,
        torch.where(
            g == maxc, torch.add(b - r, delta, alpha=2.0), torch.add(r - g, delta, alpha=4.0)
        ),
    )
    return maxc, delta, diff.div_(delta.clamp_min(1e-12))


def _from_hue(maxc: Tensor, delta: Tensor, h6: Tensor) -> Tensor:
    """RGB from max, chroma (max - min) and hue x 6 in [-4, 8): c = max - delta * clamp(min(k,
    4 - k), 0, 1), k = (n + 6h) mod 6, n = 5, 3, 1 for r, g, b (closed form of the HSV table)."""
    # n + 6 keeps k positive, so `frac` gives the modulo (torch.remainder is slower on CPU).
    n = torch.tensor((11.0, 9.0, 7.0), device=h6.device, dtype=h6.dtype).view(1, 3, 1, 1)
    k = torch.frac((h6 + n).mul_(1 / 6)).mul_(6.0)
    k = torch.minimum(k, 4.0 - k).clamp_(0.0, 1.0)
    return maxc - delta * k


def rgb_to_hsv(x: Tensor) -> Tensor:
    """RGB in [0, 1] (B, 3, H, W) -> HSV in [0, 1] (B, 3, H, W); hue 0 where gray."""
    maxc, delta, h6 = _hue_parts(x)
    h = torch.where(delta > 0, torch.remainder(h6 / 6.0, 1.0), torch.zeros_like(h6))
    s = delta / maxc.clamp_min(1e-12)
    return torch.cat([h, s, maxc], 1)


def hsv_to_rgb(x: Tensor) -> Tensor:
    """HSV in [0, 1] (B, 3, H, W) -> RGB in [0, 1] (B, 3, H, W)."""
    h, s, v = x.split(1, 1)
    return _from_hue(v, v * s, h * 6.0)


def adjust_hue(x: Tensor, shift: Tensor) -> Tensor:
    """Rotate the hue of RGB (B, 3, H, W) by `shift` turns (B, 1, 1, 1), as in HSV space."""
    maxc, delta, h6 = _hue_parts(x)
    shift = shift - torch.round(shift)  # into [-0.5, 0.5]: hue is periodic
    return _from_hue(maxc, delta, h6.add_(shift * 6.0))


def jitter_factors(
    n: int,
    generator: torch.Generator,
    brightness: float = 0.4,
    contrast: float = 0.4,
    saturation: float = 0.4,
    hue: float = 0.4,
) -> Tensor:
    """Per-image jitter parameters (n, 4) float32 on the generator's device: brightness,
    contrast and saturation factors from [max(0, 1 - s), 1 + s], hue shift (turns) from
    [-hue, hue], as torchvision draws them. A zero strength draws nothing and gives the identity
    (factor 1, shift 0), so the generator advances only for the jitters in use."""
    out = torch.tensor([1.0, 1.0, 1.0, 0.0], device=generator.device).repeat(n, 1)
    for i, s in enumerate((brightness, contrast, saturation)):
        if s > 0:
            out[:, i] = _uniform(n, max(0.0, 1 - s), 1 + s, generator, out).view(n)
    if hue > 0:
        out[:, 3] = _uniform(n, -hue, hue, generator, out).view(n)
    return out


def apply_color_jitter(
    x: Tensor, factors: Tensor, active: tuple[bool, bool, bool, bool] = (True,) * 4
) -> Tensor:
    """Brightness, contrast, saturation then hue (that fixed order) on the RGB channels of x
    (B, C, H, W) with `factors` (B, 4) from `jitter_factors`; `active` skips steps (their
    identity factors would only add rounding). Other channels (depth) pass through.

    Brightness: x f. Contrast: blend with the image's mean luma (ITU-R 601), m (1 - f) + x f.
    Saturation: blend with the pixel's luma. Hue: rotate the HSV hue by the shift. Each step
    clamps to [0, 1], as torchvision's functional ops do.
    """
    xf, was_uint8 = _as_float(x)
    rgb, rest = xf[:, :3], xf[:, 3:]
    n = x.shape[0]
    f = factors.to(rgb.device, rgb.dtype).view(n, 4, 1, 1)
    if active[0]:
        rgb = (rgb * f[:, 0:1]).clamp_(0, 1)
    if active[1]:
        # The mean luma is the luma of the channel means (luma is linear).
        w = torch.tensor(_GRAY, device=rgb.device, dtype=rgb.dtype)
        mean = (rgb.mean(dim=(2, 3)) @ w).view(n, 1, 1, 1)
        rgb = torch.addcmul((1 - f[:, 1:2]) * mean, rgb, f[:, 1:2]).clamp_(0, 1)
    if active[2]:
        rgb = torch.addcmul(_gray(rgb).mul_(1 - f[:, 2:3]), rgb, f[:, 2:3]).clamp_(0, 1)
    if active[3]:
        rgb = adjust_hue(rgb, f[:, 3:4])
    out = torch.cat([rgb, rest], 1) if rest.shape[1] else rgb
    return _back(out, was_uint8)


def color_jitter(
    x: Tensor,
    generator: torch.Generator,
    brightness: float = 0.4,
    contrast: float = 0.4,
    saturation: float = 0.4,
    hue: float = 0.4,
) -> Tensor:
    """Per-image random brightness, contrast, saturation and hue, as torchvision's ColorJitter.

    Factors are drawn as torchvision does (`jitter_factors`) but per image rather than one per
    batch, and applied in a fixed order (torchvision shuffles the order per call; see
    `apply_color_jitter`). Channels past the first three (depth) pass through unchanged.
    """
    strengths = (brightness, contrast, saturation, hue)
    if max(strengths) <= 0:
        return x
    factors = jitter_factors(x.shape[0], generator, *strengths)
    return apply_color_jitter(x, factors, tuple(s > 0 for s in strengths))  # type: ignore[arg-type]


def shift_offsets(n: int, pad: int, generator: torch.Generator) -> Tensor:
    """Per-image crop offsets (n, 2) int64 (row, column) into the image padded by `pad`, each
    uniform in 0 .. 2 pad; offset pad is no shift."""
    return torch.randint(0, 2 * pad + 1, (n, 2), generator=generator, device=generator.device)


def apply_shift(x: Tensor, offsets: Tensor, pad: int) -> Tensor:
    """Crop x (B, C, H, W), edge-padded by `pad`, at per-image `offsets` (B, 2): pixel (i, j)
    of the result is x[clip(i + dy - pad), clip(j + dx - pad)]."""
    n, _, h, w = x.shape
    padded = F.pad(x.float() if x.dtype == torch.uint8 else x, (pad,) * 4, mode="replicate")
    padded = padded.to(x.dtype)
    off = offsets.to(x.device)
    rows = (torch.arange(h, device=x.device).view(1, h) + off[:, :1]).view(n, 1, h, 1)
    cols = (torch.arange(w, device=x.device).view(1, w) + off[:, 1:]).view(n, 1, 1, w)
    c = x.shape[1]
    wp = w + 2 * pad
    flat = padded.flatten(2)  # (n, c, (h + 2 pad) * (w + 2 pad))
    index = (rows * wp + cols).expand(n, c, h, w).reshape(n, c, h * w)
    return flat.gather(2, index).view(n, c, h, w)


def random_shift(x: Tensor, pad: int, generator: torch.Generator) -> Tensor:
    """Per-image random translation by up to `pad` pixels with edge replication (DrQ-v2).

    The public code does this with grid_sample at whole-pixel offsets; an integer gather gives
    the same image, exactly, for any dtype and all channels alike.
    """
    if pad <= 0:
        return x
    return apply_shift(x, shift_offsets(x.shape[0], pad, generator), pad)


def augment(
    x: Tensor, generator: torch.Generator, jitter: tuple[float, float, float, float], pad: int
) -> Tensor:
    """Colour jitter (RGB channels) then random shift (all channels), per image."""
    return random_shift(color_jitter(x, generator, *jitter), pad, generator)
