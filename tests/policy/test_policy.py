"""Policy network: presets, shapes, step/sequence agreement, augmentations, encoder loading."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from pirlnav.policy.augment import (
    adjust_hue,
    color_jitter,
    hsv_to_rgb,
    random_shift,
    rgb_to_hsv,
)
from pirlnav.policy.config import PRESETS, PolicyConfig, preset
from pirlnav.policy.gru import gru_loop
from pirlnav.policy.net import (
    PARAMETER_GROUPS,
    ObjectNavPolicy,
    load_pretrained_encoder,
    obs_to_tensors,
    with_elevation,
)


def gen(seed: int = 0) -> torch.Generator:
    """A seeded torch generator."""
    return torch.Generator().manual_seed(seed)


def fake_obs(cfg: PolicyConfig, lead: tuple[int, ...], seed: int = 0) -> dict[str, torch.Tensor]:
    """Random observations shaped as the env's, with leading dims `lead`."""
    g, s = gen(seed), cfg.image_size
    return {
        "rgb": torch.randint(0, 256, (*lead, s, s, 3), generator=g, dtype=torch.uint8),
        "depth": torch.rand(*lead, s, s, 1, generator=g),
        "gps": torch.randn(*lead, 2, generator=g),
        "compass": torch.rand(*lead, 1, generator=g) * 6 - 3,
        "elevation": torch.randn(*lead, 1, generator=g) * 3,
        "objectgoal": torch.randint(0, 6, (*lead, 1), generator=g),
    }


@pytest.fixture(scope="module")
def paper_policy() -> ObjectNavPolicy:
    """The paper-sized policy, built once (orthogonal init of the 2048-wide GRU takes seconds)."""
    return ObjectNavPolicy(preset("paper"))


def small_resnet_cfg(**kw) -> PolicyConfig:
    """A narrow ResNet-50-GN policy for fast tests of the ResNet code path."""
    base = dict(
        encoder="resnet50_gn", base_planes=8, groups=4, image_size=64, rnn_layers=1, hidden_size=32
    )
    return PolicyConfig(**{**base, **kw})


def test_presets_and_errors():
    assert set(PRESETS) == {"paper", "tiny", "small"}
    p = preset("paper")
    assert (p.encoder, p.base_planes, p.groups, p.image_size) == ("resnet50_gn", 32, 16, 256)
    assert (p.rnn_layers, p.hidden_size, p.embed_size, p.visual_size) == (2, 2048, 32, 512)
    assert p.jitter == (0.4, 0.4, 0.4, 0.4) and p.shift_pad_px == 16 and not p.use_depth
    assert preset("tiny").image_size == 64 and preset("tiny").shift_pad_px == 4
    assert preset("small").image_size == 128 and preset("small").shift_pad_px == 8
    with pytest.raises(ValueError, match="unknown policy preset 'huge'"):
        preset("huge")
    with pytest.raises(ValueError, match="unknown policy encoder"):
        PolicyConfig(encoder="vit")
    with pytest.raises(ValueError, match="multiple of 32"):
        PolicyConfig(image_size=100)
    with pytest.raises(ValueError, match="hidden_size"):
        PolicyConfig(hidden_size=0)


def test_paper_parameter_count(paper_policy):
    n = sum(p.numel() for p in paper_policy.parameters())
    print(f"paper preset parameters: {n:,}")
    assert 45e6 < n < 53e6  # REFERENCE.md "Policy": about 49M
    enc = paper_policy.visual_encoder
    assert enc.backbone.final_channels == 1024 and enc.output_shape == (32, 8, 8)
    assert paper_policy.rnn_input_size == 640


def test_parameter_groups_partition(paper_policy):
    groups = paper_policy.parameter_groups()
    assert tuple(groups) == PARAMETER_GROUPS
    ids = [id(p) for ps in groups.values() for p in ps]
    assert len(ids) == len(set(ids)) == len(list(paper_policy.parameters()))
    assert sum(p.numel() for p in groups["critic"]) == 2049
    assert sum(p.numel() for p in groups["actor"]) == 2048 * 6 + 6


def check_step_matches_sequence(policy: ObjectNavPolicy, t_len: int, n: int) -> None:
    """forward_sequence equals stepping forward() with the same masks (resets included)."""
    cfg = policy.cfg
    obs = fake_obs(cfg, (t_len, n))
    prev = torch.randint(0, 6, (t_len, n), generator=gen(1))
    masks = torch.ones(t_len, n)
    masks[0] = 0
    masks[min(2, t_len - 1), 0] = 0  # env 0 starts a new episode mid-sequence
    h0 = torch.randn(cfg.rnn_layers, n, cfg.hidden_size, generator=gen(2))
    with torch.no_grad():
        logits, values, h_seq = policy.forward_sequence(obs, prev, masks, h0)
        assert logits.shape == (t_len, n, 6) and values.shape == (t_len, n, 1)
        assert h_seq.shape == h0.shape
        h = h0
        for t in range(t_len):
            step = {k: v[t] for k, v in obs.items()}
            lg, v, h = policy(step, prev[t], masks[t], h)
            assert lg.shape == (n, 6) and v.shape == (n, 1)
            torch.testing.assert_close(lg, logits[t], atol=1e-4, rtol=1e-4)
            torch.testing.assert_close(v, values[t], atol=1e-4, rtol=1e-4)
        torch.testing.assert_close(h, h_seq, atol=1e-4, rtol=1e-4)


@pytest.mark.parametrize("name", ["tiny", "small"])
def test_cpu_presets_step_matches_sequence(name):
    check_step_matches_sequence(ObjectNavPolicy(preset(name)), t_len=5, n=3)


def test_paper_step_matches_sequence(paper_policy):
    check_step_matches_sequence(paper_policy, t_len=2, n=2)


def test_gru_loop_matches_nn_gru_with_resets():
    cfg = dataclasses.replace(preset("tiny"), rnn_layers=2, hidden_size=16, visual_size=8)
    policy = ObjectNavPolicy(cfg).double()
    t_len, n = 7, 3
    x = torch.randn(t_len, n, policy.rnn_input_size, dtype=torch.double, generator=gen(0))
    masks = torch.ones(t_len, n, dtype=torch.double)
    masks[0, 1] = masks[3, 0] = masks[3, 2] = masks[5, 1] = 0
    h0 = torch.randn(2, n, 16, dtype=torch.double, generator=gen(1))
    w_out, w_h = (
        torch.randn(t_len, n, 16, generator=gen(2)),
        torch.randn(2, n, 16, generator=gen(3)),
    )
    results = []
    for impl in ("loop", "torch"):
        xi, hi = x.clone().requires_grad_(), h0.clone().requires_grad_()
        out, h = policy.run_rnn(xi, masks, hi, impl)
        loss = (out * w_out).sum() + (h * w_h).sum()
        grads = torch.autograd.grad(loss, [xi, hi, *policy.rnn.parameters()])
        results.append((out, h, *grads))
    for a, b in zip(*results, strict=True):
        torch.testing.assert_close(a, b)
    with torch.no_grad():  # the no-grad path (rollouts) gives the same outputs
        out, h = policy.run_rnn(x, masks, h0, "loop")
        direct, _ = gru_loop(policy.rnn, x, masks, h0)  # policy.gru, as run_rnn calls it
    torch.testing.assert_close(out, results[1][0])
    assert torch.equal(direct, out)
    with pytest.raises(ValueError, match="unknown rnn impl"):
        policy.run_rnn(x, masks, h0, "cudnn")


def test_episode_start_ignores_hidden_and_prev_action():
    policy = ObjectNavPolicy(preset("tiny")).eval()
    obs = fake_obs(policy.cfg, (4,))
    masks = torch.zeros(4)
    h_a = torch.randn(1, 4, policy.cfg.hidden_size, generator=gen(3))
    with torch.no_grad():
        la, va, _ = policy(obs, torch.tensor([0, 1, 2, 3]), masks, h_a)
        lb, vb, _ = policy(obs, torch.tensor([5, 4, 3, 2]), masks, policy.initial_hidden(4))
        lc, _, _ = policy(obs, torch.tensor([5, 4, 3, 2]), torch.ones(4), policy.initial_hidden(4))
    torch.testing.assert_close(la, lb)
    torch.testing.assert_close(va, vb)
    assert not torch.allclose(la, lc)


@pytest.mark.parametrize("name", ["tiny", "small"])
def test_frames_normalised_in_their_own_layout_match_the_channels_first_path(name):
    # `prepare` normalises the channels-first view of uint8 (B, S, S, 3) frames, as acting and
    # evaluation pass them, in the frames' own layout: the encoder must see the same numbers,
    # bit for bit, in the same channels-last layout as the general path gives.
    policy = ObjectNavPolicy(preset(name)).eval()
    enc = policy.visual_encoder
    view = fake_obs(policy.cfg, (5,))["rgb"].permute(0, 3, 1, 2)
    fast = enc.prepare(view)
    general = enc.prepare(view.contiguous()).contiguous(memory_format=torch.channels_last)
    assert torch.equal(fast, general) and fast.stride() == general.stride()
    with torch.no_grad():
        assert torch.equal(enc.encode(fast), enc.encode(general))


def test_resnet18_depth_and_resize():
    cfg = small_resnet_cfg(encoder="resnet18_gn", use_depth=True)
    policy = ObjectNavPolicy(cfg)
    assert policy.visual_encoder.backbone.conv1.in_channels == 4
    obs = fake_obs(cfg, (2,))
    obs["rgb"] = torch.randint(0, 256, (2, 80, 96, 3), dtype=torch.uint8, generator=gen(4))
    obs["depth"] = torch.rand(2, 80, 96, 1, generator=gen(5))
    logits, values, h = policy(
        obs, torch.zeros(2, dtype=torch.long), torch.zeros(2), policy.initial_hidden(2)
    )
    assert logits.shape == (2, 6) and values.shape == (2, 1) and h.shape == (1, 2, 32)
    with torch.no_grad():  # augmented RGB-D frames of another size: resized, then augmented
        assert policy.visual_features(obs, gen(6)).shape == (2, cfg.visual_size)


def test_obs_to_tensors_dtypes():
    rng = np.random.default_rng(0)
    obs = {
        "rgb": rng.integers(0, 256, (2, 8, 8, 3), dtype=np.uint8),
        "depth": rng.random((2, 8, 8, 1), dtype=np.float32),
        "gps": rng.random((2, 2), dtype=np.float32),
        "compass": rng.random((2, 1), dtype=np.float32),
        "objectgoal": np.array([[1], [5]], dtype=np.int64),
        "other": np.zeros(2),
    }
    t = obs_to_tensors(obs, "cpu")
    assert set(t) == {"rgb", "depth", "gps", "compass", "objectgoal"}  # no elevation: not given
    assert t["rgb"].dtype == torch.uint8 and t["objectgoal"].dtype == torch.int64
    assert t["gps"].dtype == torch.float32 and t["rgb"].shape == (2, 8, 8, 3)


def test_critic_near_zero():
    policy = ObjectNavPolicy(preset("tiny"))
    policy.init_critic_near_zero(generator=gen(0))
    assert policy.critic.weight.abs().max() < 1e-2 and policy.critic.bias.abs().max() == 0
    obs = fake_obs(policy.cfg, (3,))
    with torch.no_grad():
        _, v, _ = policy(
            obs, torch.zeros(3, dtype=torch.long), torch.zeros(3), policy.initial_hidden(3)
        )
    assert v.abs().max() < 0.05
    policy.init_critic_near_zero(std=0.0)
    assert policy.critic.weight.abs().max() == 0


def test_augment_shapes_dtypes_determinism():
    x8 = torch.randint(0, 256, (6, 3, 32, 32), dtype=torch.uint8, generator=gen(0))
    xf = torch.rand(6, 4, 32, 32, generator=gen(1))
    for x in (x8, xf):
        a = random_shift(color_jitter(x, gen(7)), 4, gen(8))
        b = random_shift(color_jitter(x, gen(7)), 4, gen(8))
        c = random_shift(color_jitter(x, gen(9)), 4, gen(10))
        assert a.shape == x.shape and a.dtype == x.dtype
        assert torch.equal(a, b) and not torch.equal(a, c)
    assert torch.equal(color_jitter(xf, gen(0))[:, 3], xf[:, 3])  # depth untouched by jitter
    assert torch.equal(color_jitter(xf, gen(0), 0, 0, 0, 0), xf)
    assert torch.equal(random_shift(x8, 0, gen(0)), x8)


def test_random_shift_is_a_crop_of_the_padded_image():
    x = torch.rand(5, 2, 12, 12, generator=gen(0))
    y = random_shift(x, 3, gen(1))
    off = torch.randint(0, 7, (5, 2), generator=gen(1))  # the same draw random_shift made
    padded = F.pad(x, (3, 3, 3, 3), mode="replicate")
    for i, (dy, dx) in enumerate(off.tolist()):
        assert torch.equal(y[i], padded[i, :, dy : dy + 12, dx : dx + 12])


def test_hsv_round_trip_and_hue_shift():
    x = torch.rand(4, 3, 9, 9, generator=gen(0))
    torch.testing.assert_close(hsv_to_rgb(rgb_to_hsv(x)), x, atol=1e-5, rtol=0)
    red = torch.zeros(1, 3, 1, 1)
    red[0, 0] = 1
    hsv = rgb_to_hsv(red)
    assert hsv.flatten().tolist() == [0.0, 1.0, 1.0]
    hsv[:, 0] = 1 / 3  # a third of the way round: green
    torch.testing.assert_close(hsv_to_rgb(hsv).flatten(), torch.tensor([0.0, 1.0, 0.0]))
    shift = torch.tensor([0.3, -0.4, 0.5, 1.2]).view(4, 1, 1, 1)
    hsv = rgb_to_hsv(x)
    hsv[:, :1] = torch.remainder(hsv[:, :1] + shift, 1.0)
    torch.testing.assert_close(adjust_hue(x, shift), hsv_to_rgb(hsv), atol=1e-5, rtol=0)
    torch.testing.assert_close(adjust_hue(x, torch.ones(4, 1, 1, 1)), x, atol=1e-5, rtol=0)


def test_policy_applies_augmentation_only_with_a_generator():
    policy = ObjectNavPolicy(preset("tiny"))
    obs = {"rgb": fake_obs(policy.cfg, (3,))["rgb"]}
    with torch.no_grad():
        plain = policy.visual_features(obs)
        assert torch.equal(plain, policy.visual_features(obs))
        a = policy.visual_features(obs, gen(5))
        assert torch.equal(a, policy.visual_features(obs, gen(5)))
        assert not torch.equal(a, plain)
        off = ObjectNavPolicy(dataclasses.replace(preset("tiny"), augment=False))
        assert torch.equal(off.visual_features(obs, gen(5)), off.visual_features(obs))


def test_ovrl_checkpoint_round_trip(tmp_path):
    cfg = small_resnet_cfg()
    src = ObjectNavPolicy(cfg, gen(1))
    teacher = {
        f"module.backbone.{k}": v for k, v in src.visual_encoder.backbone.state_dict().items()
    }
    teacher["module.head.mlp.0.weight"] = torch.zeros(4, 4)  # DINO head: not ours
    path = tmp_path / "ovrl.pth"
    torch.save({"teacher": teacher, "student": {}, "epoch": 3}, path)

    dst = ObjectNavPolicy(cfg, gen(2))
    assert not torch.equal(
        dst.visual_encoder.backbone.conv1.weight, src.visual_encoder.backbone.conv1.weight
    )
    report = load_pretrained_encoder(dst, path)
    for k, v in src.visual_encoder.backbone.state_dict().items():
        assert torch.equal(dst.visual_encoder.backbone.state_dict()[k], v), k
    assert report.unexpected == ["module.head.mlp.0.weight"]
    assert report.missing and all(k.startswith("compression.") for k in report.missing)
    assert len(report.loaded) == len(src.visual_encoder.backbone.state_dict())
    assert str(path) in report.summary()

    # A plain `state_dict` with bare trunk keys, one of them the wrong shape (e.g. RGB-D stem).
    bare = dict(src.visual_encoder.backbone.state_dict())
    bare["conv1.weight"] = torch.zeros(8, 4, 7, 7)
    torch.save({"state_dict": bare}, tmp_path / "bare.pt")
    report = load_pretrained_encoder(ObjectNavPolicy(cfg, gen(3)), tmp_path / "bare.pt")
    assert report.mismatched and report.mismatched[0].startswith("backbone.conv1.weight")
    assert "backbone.conv1.weight" in report.missing


def test_bad_encoder_checkpoints(tmp_path):
    policy = ObjectNavPolicy(preset("tiny"))
    missing = tmp_path / "nope.pth"
    with pytest.raises(ValueError, match="nope.pth: cannot read"):
        load_pretrained_encoder(policy, missing)
    junk = tmp_path / "junk.pth"
    junk.write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="junk.pth: cannot read"):
        load_pretrained_encoder(policy, junk)
    other = tmp_path / "other.pth"
    torch.save({"model": {"decoder.weight": torch.zeros(3)}}, other)
    with pytest.raises(ValueError, match="other.pth: no tensor matches"):
        load_pretrained_encoder(policy, other)


def test_tiny_supervised_fit_lowers_loss():
    torch.manual_seed(0)  # only for torch internals; all our draws use explicit generators
    policy = ObjectNavPolicy(preset("tiny"), gen(0))
    t_len, n = 8, 4
    obs = fake_obs(policy.cfg, (t_len, n))
    prev = torch.randint(0, 6, (t_len, n), generator=gen(1))
    labels = torch.randint(0, 6, (t_len, n), generator=gen(2))
    masks = torch.ones(t_len, n)
    masks[0] = 0
    opt = torch.optim.Adam(policy.parameters(), lr=1e-3, eps=1e-5)
    losses = []
    for _ in range(25):
        logits, _, _ = policy.forward_sequence(obs, prev, masks, policy.initial_hidden(n))
        loss = F.cross_entropy(logits.flatten(0, 1), labels.flatten())
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert losses[-1] < 0.5 * losses[0], losses


def test_policy_from_state_loads_every_weight_without_initialising():
    from dataclasses import asdict

    from pirlnav.policy.net import policy_from_state

    src = ObjectNavPolicy(preset("tiny"), gen(7))
    loaded = policy_from_state({"policy": src.state_dict(), "policy_config": asdict(src.cfg)})
    want, got = src.state_dict(), loaded.state_dict()
    assert list(want) == list(got)
    for name in want:
        assert torch.equal(want[name], got[name]), name
    assert loaded.obs_keys == ("rgb", "gps", "compass", "objectgoal")  # no depth: not used
    from pirlnav.policy.net import OBS_DTYPES, OBS_KEYS

    assert tuple(OBS_DTYPES) == OBS_KEYS


def test_with_elevation_acts_as_before_and_then_learns_from_the_height():
    """A policy widened to read elevation gives the same logits and values as the one it came
    from, whatever the height; the new GRU input column gets a gradient and sits in a group
    that every BC recipe trains (the embeddings stay frozen), so RL can learn to use it."""
    from pirlnav.learn.finetune import RECIPES

    src = ObjectNavPolicy(preset("tiny"), gen(3)).eval()
    wide = with_elevation(src).eval()
    assert wide.cfg.elevation and not src.cfg.elevation and with_elevation(wide) is wide
    assert wide.obs_keys == ("rgb", "gps", "compass", "elevation", "objectgoal")
    assert wide.rnn_input_size == src.rnn_input_size + 1
    obs = fake_obs(src.cfg, (5,))
    prev, masks, h = torch.tensor([0, 1, 2, 3, 4]), torch.ones(5), src.initial_hidden(5)
    higher = {**obs, "elevation": obs["elevation"] + 3.0}
    with torch.no_grad():
        want, got, up = (
            src(obs, prev, masks, h),
            wide(obs, prev, masks, h),
            wide(higher, prev, masks, h),
        )
    for a, b, c in zip(want[:2], got[:2], up[:2], strict=True):
        assert torch.equal(a, b) and torch.equal(a, c)
    logits, _, _ = wide(obs, prev, masks, h)
    logits[:, 1].sum().backward()
    weight = wide.rnn.weight_ih_l0
    assert weight.grad[:, -1].abs().sum() > 0
    assert any(p is weight for p in wide.parameter_groups()["rnn"])
    assert all("rnn" not in r.frozen for r in RECIPES.values())
    with torch.no_grad():  # once trained, the height changes what the policy does
        weight[:, -1] = 0.5
        a, _, _ = wide(obs, prev, masks, h)
        b, _, _ = wide(higher, prev, masks, h)
    assert not torch.allclose(a, b)


def test_host_to_device_on_the_cpu_casts_and_pins_nothing():
    from pirlnav.policy.transfer import HostToDevice

    obs = {"rgb": np.zeros((2, 4, 4, 3), np.uint8), "gps": np.ones((2, 2), np.float64)}
    to = HostToDevice("cpu")
    out = to(obs, {"gps": torch.float32})
    assert out["rgb"].dtype == torch.uint8 and out["gps"].dtype == torch.float32
    assert torch.equal(out["gps"], torch.ones(2, 2)) and not to._pinned
