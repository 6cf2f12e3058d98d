"""BC / RL augmentation in one pass on the CPU: uint8 NHWC frames -> normalised float NCHW.

`augment_frames` does what `pirlnav.policy.augment` does with torch (colour jitter in the fixed
order brightness, contrast, saturation, hue; then random shift with edge replication; the same
draws from the same generator), then the encoder's normalisation (x * scale + shift), in one
numba kernel parallel over images. It reads the env's frames as they are and writes only the
tensor the encoder's first conv reads: no float copy, no per-step intermediates, and no padded
copy. On 2 cores, 512 frames at 64x64 take about 7 ms in the kernel against about 50 ms for the
torch ops (docs/performance.md, "Behaviour cloning").

The torch functions stay the reference (tests check the two agree) and the path on GPUs.
"""

from __future__ import annotations

import numba as nb
import numpy as np
import torch
from torch import Tensor

from pirlnav.policy.augment import jitter_factors, shift_offsets

_R, _G, _B = np.float32(0.299), np.float32(0.587), np.float32(0.114)  # ITU-R 601, as augment.py


@nb.njit(cache=True, fastmath=True, inline="always")
def _clamp01(v):
    """v clipped to [0, 1]."""
    return min(max(v, np.float32(0.0)), np.float32(1.0))


@nb.njit(cache=True, fastmath=True, inline="always")
def _hue_channel(maxc, delta, h6, n):
    """One channel of RGB from max, chroma and hue x 6 (augment._from_hue; n = 11, 9, 7)."""
    k = (h6 + n) * np.float32(1.0 / 6.0)
    k = (k - np.floor(k)) * np.float32(6.0)
    k = min(max(min(k, np.float32(4.0) - k), np.float32(0.0)), np.float32(1.0))
    return maxc - delta * k


@nb.njit(parallel=True, cache=True, fastmath=True)
def _augment_kernel(rgb, depth, factors, offsets, pad, scale, shift, out):
    """out[b, c, i, j] = jitter(rgb[b, si, sj])[c] * scale[c] + shift[c], (si, sj) the shifted,
    edge-clipped source pixel; depth (B, H, W, 0 or 1) is shifted but not jittered.

    Row by row: gather the shifted source row into three float rows, then one branch-free loop
    over them that the compiler vectorises. Factors of 1 are exact identities in these formulas
    (x * 1 + m * 0), so only a zero hue shift needs its own loop (HSV round trips round)."""
    n, h, w, _ = rgb.shape
    inv = np.float32(1.0 / 255.0)
    one = np.float32(1.0)
    for b in nb.prange(n):
        fb, fc, fs, fh = factors[b, 0] * inv, factors[b, 1], factors[b, 2], factors[b, 3]
        # Contrast blends with the mean luma of the brightness-adjusted (unshifted) image.
        total = 0.0
        if fc != 1.0:
            for i in range(h):
                for j in range(w):
                    r = _clamp01(np.float32(rgb[b, i, j, 0]) * fb)
                    g = _clamp01(np.float32(rgb[b, i, j, 1]) * fb)
                    bl = _clamp01(np.float32(rgb[b, i, j, 2]) * fb)
                    total += _R * r + _G * g + _B * bl
        mean_part = np.float32(total / (h * w)) * (one - fc)
        hue6 = (fh - np.float32(np.round(fh))) * np.float32(6.0)  # periodic: [-0.5, 0.5] turns
        s0, s1, s2, t0, t1, t2 = scale[0], scale[1], scale[2], shift[0], shift[1], shift[2]
        dy, dx = offsets[b, 0] - pad, offsets[b, 1] - pad
        rr = np.empty(w, np.float32)
        gg = np.empty(w, np.float32)
        bb = np.empty(w, np.float32)
        for i in range(h):
            si = min(max(i + dy, 0), h - 1)
            for j in range(w):
                sj = min(max(j + dx, 0), w - 1)
                rr[j] = rgb[b, si, sj, 0]
                gg[j] = rgb[b, si, sj, 1]
                bb[j] = rgb[b, si, sj, 2]
            for j in range(w):
                r = _clamp01(mean_part + _clamp01(rr[j] * fb) * fc)
                g = _clamp01(mean_part + _clamp01(gg[j] * fb) * fc)
                bl = _clamp01(mean_part + _clamp01(bb[j] * fb) * fc)
                gray = (_R * r + _G * g + _B * bl) * (one - fs)
                rr[j] = _clamp01(gray + r * fs)
                gg[j] = _clamp01(gray + g * fs)
                bb[j] = _clamp01(gray + bl * fs)
            if hue6 != 0.0:
                for j in range(w):
                    r, g, bl = rr[j], gg[j], bb[j]
                    maxc = max(r, max(g, bl))
                    delta = maxc - min(r, min(g, bl))
                    inv_d = one / max(delta, np.float32(1e-12))  # gray: any hue, delta 0
                    h6 = np.float32(4.0) + (r - g) * inv_d
                    h6 = np.float32(2.0) + (bl - r) * inv_d if g == maxc else h6
                    h6 = (g - bl) * inv_d if r == maxc else h6
                    h6 += hue6
                    rr[j] = _hue_channel(maxc, delta, h6, np.float32(11.0))
                    gg[j] = _hue_channel(maxc, delta, h6, np.float32(9.0))
                    bb[j] = _hue_channel(maxc, delta, h6, np.float32(7.0))
            for j in range(w):
                out[b, 0, i, j] = rr[j] * s0 + t0
                out[b, 1, i, j] = gg[j] * s1 + t1
                out[b, 2, i, j] = bb[j] * s2 + t2
            for c in range(depth.shape[3]):
                for j in range(w):
                    sj = min(max(j + dx, 0), w - 1)
                    out[b, 3 + c, i, j] = depth[b, si, sj, c] * scale[3 + c] + shift[3 + c]


def can_fuse(rgb: Tensor, size: int, depth: Tensor | None = None) -> bool:
    """Whether `augment_frames` applies: uint8 CPU frames (B, size, size, 3), and depth, if
    given, float CPU (B, size, size, 1)."""
    ok = (
        rgb.device.type == "cpu"
        and rgb.dtype == torch.uint8
        and rgb.dim() == 4
        and tuple(rgb.shape[1:]) == (size, size, 3)
    )
    if depth is not None:
        ok = ok and depth.device.type == "cpu" and depth.is_floating_point()
        ok = ok and tuple(depth.shape) == (*rgb.shape[:3], 1)
    return ok


def augment_frames(
    rgb: Tensor,
    generator: torch.Generator,
    jitter: tuple[float, float, float, float],
    pad: int,
    scale: Tensor,
    shift: Tensor,
    depth: Tensor | None = None,
    channels_last: bool = False,
) -> Tensor:
    """Jittered, shifted and normalised encoder input (B, 3 [+1], H, W) float32 from uint8 RGB
    (B, H, W, 3) and optional depth (B, H, W, 1) in [0, 1], on the CPU.

    Equal (to float rounding) to `apply_shift(apply_color_jitter(rgb / 255 [+ depth]), pad)
    * scale + shift` with the parameters `augment.augment` would draw from `generator`, which
    advances exactly as there. `scale` and `shift` hold one value per output channel.
    `channels_last` lays the result out in torch's channels_last memory format (same shape).
    """
    n = rgb.shape[0]
    factors = jitter_factors(n, generator, *jitter).cpu().numpy()
    offsets = (
        shift_offsets(n, pad, generator).cpu().numpy()
        if pad > 0
        else np.full((n, 2), 0, dtype=np.int64)
    )
    frames = rgb.contiguous().numpy()
    d = (
        np.zeros((n, frames.shape[1], frames.shape[2], 0), np.float32)
        if depth is None
        else np.ascontiguousarray(depth.detach().to(torch.float32).numpy())
    )
    c = 3 + d.shape[3]
    sc = np.ascontiguousarray(scale.detach().reshape(-1).to(torch.float32).numpy())
    sh = np.ascontiguousarray(shift.detach().reshape(-1).to(torch.float32).numpy())
    if sc.shape[0] != c or sh.shape[0] != c:
        raise ValueError(f"augment_frames: scale and shift need {c} values, got {sc.shape[0]}")
    h, w = frames.shape[1], frames.shape[2]
    if channels_last:
        out = torch.empty((n, h, w, c), dtype=torch.float32).permute(0, 3, 1, 2)
    else:
        out = torch.empty((n, c, h, w), dtype=torch.float32)
    _augment_kernel(frames, d, factors, offsets, max(pad, 0), sc, sh, out.numpy())
    return out
