"""The one-pass numba augmentation agrees with the torch reference ops it replaces on the CPU."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from pirlnav.policy.augment import (
    apply_color_jitter,
    apply_shift,
    augment,
    jitter_factors,
    shift_offsets,
)
from pirlnav.policy.config import preset
from pirlnav.policy.encoders import RGB_MEAN, RGB_STD
from pirlnav.policy.fused_augment import augment_frames, can_fuse
from pirlnav.policy.net import ObjectNavPolicy

JITTER = (0.4, 0.4, 0.4, 0.4)


def gen(seed: int = 0) -> torch.Generator:
    """A seeded torch generator."""
    return torch.Generator().manual_seed(seed)


def norm(c: int = 3) -> tuple[torch.Tensor, torch.Tensor]:
    """The encoder's per-channel scale and shift (depth: mean 0.5, std 0.5)."""
    mean = torch.tensor(RGB_MEAN + (0.5,) * (c - 3))
    std = torch.tensor(RGB_STD + (0.5,) * (c - 3))
    return 1 / std, -mean / std


def frames(n: int = 6, h: int = 12, w: int = 10, seed: int = 0) -> torch.Tensor:
    """Random uint8 NHWC frames with gray pixels, pure primaries and two-way ties mixed in."""
    x = torch.randint(0, 256, (n, h, w, 3), dtype=torch.uint8, generator=gen(seed))
    x[:, 0, :3] = torch.tensor([[200, 200, 200], [255, 0, 0], [90, 90, 10]], dtype=torch.uint8)
    x[:, 1, :3] = torch.tensor([[0, 0, 0], [10, 250, 250], [255, 255, 255]], dtype=torch.uint8)
    return x


def reference(x: torch.Tensor, factors, offsets, pad: int, depth=None) -> torch.Tensor:
    """The torch ops on float NCHW, then the encoder's normalisation."""
    xf = x.permute(0, 3, 1, 2).float() / 255
    if depth is not None:
        xf = torch.cat([xf, depth.permute(0, 3, 1, 2)], 1)
    y = apply_color_jitter(xf, factors)
    y = apply_shift(y, offsets, pad) if pad else y
    scale, shift = norm(xf.shape[1])
    return y * scale.view(1, -1, 1, 1) + shift.view(1, -1, 1, 1)


@pytest.mark.parametrize("pad", [0, 3])
@pytest.mark.parametrize("with_depth", [False, True])
def test_matches_torch_reference_for_the_same_draws(pad, with_depth):
    x = frames()
    depth = torch.rand(6, 12, 10, 1, generator=gen(1)) if with_depth else None
    out = augment_frames(x, gen(5), JITTER, pad, *norm(4 if with_depth else 3), depth)
    g = gen(5)  # the draws augment_frames made, in its order
    factors = jitter_factors(6, g, *JITTER)
    offsets = shift_offsets(6, pad, g) if pad else None
    assert out.shape == (6, 4 if with_depth else 3, 12, 10) and out.dtype == torch.float32
    ref = reference(x, factors, offsets, pad, depth)
    torch.testing.assert_close(out, ref, atol=1e-4, rtol=0)


def test_matches_the_torch_augment_call_and_advances_the_generator_alike():
    x = frames(8, 16, 16, seed=3)
    g1, g2 = gen(11), gen(11)
    out = augment_frames(x, g1, JITTER, 4, *norm())
    ref = augment(x.permute(0, 3, 1, 2).float() / 255, g2, JITTER, 4)
    scale, shift = norm()
    torch.testing.assert_close(
        out, ref * scale.view(1, 3, 1, 1) + shift.view(1, 3, 1, 1), atol=1e-4, rtol=0
    )
    assert torch.equal(g1.get_state(), g2.get_state())


def test_zero_strengths_and_pad_are_the_identity():
    x = frames()
    scale, shift = norm()
    out = augment_frames(x, gen(0), (0.0, 0.0, 0.0, 0.0), 0, scale, shift)
    plain = x.permute(0, 3, 1, 2).float() / 255 * scale.view(1, 3, 1, 1) + shift.view(1, 3, 1, 1)
    torch.testing.assert_close(out, plain, atol=1e-5, rtol=0)


def test_deterministic_per_seed():
    x = frames()
    a = augment_frames(x, gen(7), JITTER, 3, *norm())
    b = augment_frames(x, gen(7), JITTER, 3, *norm())
    c = augment_frames(x, gen(8), JITTER, 3, *norm())
    assert torch.equal(a, b) and not torch.equal(a, c)
    cl = augment_frames(x, gen(7), JITTER, 3, *norm(), channels_last=True)
    assert cl.is_contiguous(memory_format=torch.channels_last) and torch.equal(cl, a)


def test_can_fuse_and_bad_normalisation():
    x = frames(2, 8, 8)
    assert can_fuse(x, 8) and not can_fuse(x, 16) and not can_fuse(x.float(), 8)
    with pytest.raises(ValueError, match="scale and shift need 3 values"):
        augment_frames(x, gen(0), JITTER, 2, torch.ones(4), torch.zeros(4))


def test_policy_uses_the_fused_path_with_the_torch_paths_result():
    policy = ObjectNavPolicy(preset("tiny"))
    rgb = torch.randint(0, 256, (4, 64, 64, 3), dtype=torch.uint8, generator=gen(2))
    cfg, enc = policy.cfg, policy.visual_encoder
    with torch.no_grad():
        fused = policy.visual_features({"rgb": rgb}, gen(9))
        x = augment(rgb.permute(0, 3, 1, 2).float() / 255, gen(9), cfg.jitter, cfg.shift_pad_px)
        torch.testing.assert_close(fused, policy.visual_fc(enc(x)), atol=1e-4, rtol=1e-4)


def test_depth_policy_fused_path_matches_torch_path():
    cfg = dataclasses.replace(preset("tiny"), use_depth=True)
    policy = ObjectNavPolicy(cfg)
    rgb = torch.randint(0, 256, (3, 64, 64, 3), dtype=torch.uint8, generator=gen(2))
    depth = torch.rand(3, 64, 64, 1, generator=gen(3))
    assert can_fuse(rgb, 64, depth) and not can_fuse(rgb, 64, depth[:, :32])
    with torch.no_grad():
        fused = policy.visual_features({"rgb": rgb, "depth": depth}, gen(4))
        x = torch.cat([rgb.permute(0, 3, 1, 2).float() / 255, depth.permute(0, 3, 1, 2)], 1)
        x = augment(x, gen(4), cfg.jitter, cfg.shift_pad_px)
        ref = policy.visual_fc(policy.visual_encoder(x))
        torch.testing.assert_close(fused, ref, atol=1e-4, rtol=1e-4)
