"""BC's frame cache: frames bit-identical to replayed ones, the same demos in the same envs, the
same training, resumable from either replayer, keyed on what made it, and never half-written."""

import io

import numpy as np
import pytest
import torch

from pirlnav.config import EnvConfig, SimConfig
from pirlnav.experts.collect import collect_demos
from pirlnav.experts.demos import load_demos
from pirlnav.experts.replay import DemoReplayer
from pirlnav.learn import demo_frames
from pirlnav.learn.bc import BCTrainer, bc_frame_cache, replay_rollout
from pirlnav.learn.configs import BCConfig
from pirlnav.learn.demo_frames import CachedReplayer, FrameCache, frame_cache
from pirlnav.policy.net import OBS_KEYS
from pirlnav.task.env import load_houses

SIM = SimConfig(height=32, width=32)


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    root = tmp_path_factory.mktemp("frames")
    folder = collect_demos("sp", "train", "S", 12, root, per_house=4, progress=False)
    d = load_demos(folder)
    return root, d, load_houses(d.episodes, root / "houses")


@pytest.fixture(scope="module")
def cache(demos):
    """Every observation key (depth and elevation are float), both targets."""
    root, d, houses = demos
    return frame_cache(
        d, houses, SIM, OBS_KEYS, True, True, root / "frames", io.StringIO(), progress=False
    )


def rollouts(replayer, n, steps=40):
    return [
        replay_rollout(replayer, steps, 2.0, semantic=True, keys=OBS_KEYS, distance=True)
        for _ in range(n)
    ]


def assert_same(a: list[dict], b: list[dict]):
    for x, y in zip(a, b, strict=True):
        assert x.keys() == y.keys()
        for k in x:
            assert x[k].dtype == y[k].dtype and np.array_equal(x[k], y[k]), k


def test_cached_batches_are_the_replayed_ones_bit_for_bit(demos, cache):
    _, d, houses = demos
    assert cache.key["frames"] == d.offsets[-1] and len(cache.arrays["rgb"]) == d.offsets[-1]
    env = EnvConfig(sim=SIM, num_envs=3, seed=5)
    replayed = DemoReplayer(d, houses, env, shuffle=True)
    cached = CachedReplayer(d, cache, 3, 5, shuffle=True)
    a, b = rollouts(replayed, 6), rollouts(cached, 6)
    assert_same(a, b)
    starts = sum(int((r["masks"] == 0).sum()) for r in a)
    assert starts > len(d)  # past the end of an epoch: the queue's next order is the same too
    assert np.array_equal(cached.episode_index, replayed.env.episode_index)
    assert b[0]["rgb"].any() and b[0]["depth"].dtype == np.float32


def test_either_replayers_state_resumes_the_cached_one(demos, cache):
    _, d, houses = demos
    env = EnvConfig(sim=SIM, num_envs=3, seed=1)
    replayed = DemoReplayer(d, houses, env, shuffle=True)
    rollouts(replayed, 2)
    cached = CachedReplayer(d, cache, 3, 99, shuffle=True)  # another seed: the state rules
    cached.load_state_dict(replayed.state_dict())
    assert_same(rollouts(replayed, 3), rollouts(cached, 3))
    again = CachedReplayer(d, cache, 3, 0, shuffle=True)
    again.load_state_dict(cached.state_dict())
    assert_same(rollouts(cached, 2), rollouts(again, 2))
    with pytest.raises(ValueError, match="frame-cache replayer"):
        replayed.load_state_dict(cached.state_dict())
    with pytest.raises(ValueError, match="4 envs, expected 3"):
        again.load_state_dict(CachedReplayer(d, cache, 4, 0).state_dict())


def test_bc_from_the_cache_trains_the_same_weights(demos):
    root, d, houses = demos
    cfg = BCConfig(
        num_envs=4,
        rollout_length=16,
        total_steps=4 * 16 * 3,
        semantic_aux=1.0,
        policy={"image_size": 32},
    )
    frames = bc_frame_cache(cfg, d, houses, root / "bc-frames")
    assert frames is not None and "semantic_targets" in frames.arrays
    assert "distance_targets" not in frames.arrays and "depth" not in frames.arrays
    with_cache, without = BCTrainer(cfg, d, houses, frames=frames), BCTrainer(cfg, d, houses)
    assert isinstance(with_cache.replayer, CachedReplayer)
    for t in (with_cache, without):
        t.train(progress=False)
    for (name, p), q in zip(
        with_cache.policy.state_dict().items(), without.policy.state_dict().values(), strict=True
    ):
        assert torch.equal(p, q), name
    off = BCConfig(**{**cfg.__dict__, "frame_cache": False})
    assert bc_frame_cache(off, d, houses, root / "bc-frames") is None


def test_a_cache_is_found_again_and_keyed_on_what_made_it(demos, cache, monkeypatch):
    root, d, houses = demos
    out = io.StringIO()
    same = frame_cache(d, houses, SIM, OBS_KEYS, True, True, root / "frames", out)
    assert same.folder == cache.folder and out.getvalue() == ""  # opened, not rendered again
    folders = {cache.folder.name}
    for sim, keys, code in (
        (SimConfig(height=24, width=24), OBS_KEYS, None),
        (SIM, ("rgb", "gps", "compass", "objectgoal"), None),
        (SIM, OBS_KEYS, "another renderer"),
    ):
        if code:
            monkeypatch.setattr(demo_frames, "code_digest", lambda: code)
        key = demo_frames.frames_key(d, sim, demo_frames.frame_names(keys, True, True))
        folders.add(demo_frames.key_digest(key))
    assert len(folders) == 4
    other = d.subset([1, 0, *range(2, len(d))])  # the same demos in another order
    assert demo_frames.demos_digest(other) != demo_frames.demos_digest(d)
    with pytest.raises(ValueError, match="other demos"):
        CachedReplayer(d.subset([0, 1]), cache, 2, 0)


def test_no_room_on_disk_falls_back_to_replay_with_one_line(demos, monkeypatch):
    root, d, houses = demos

    class Usage:
        free = 10 << 20

    monkeypatch.setattr(demo_frames.shutil, "disk_usage", lambda _: Usage)
    out = io.StringIO()
    assert frame_cache(d, houses, SIM, OBS_KEYS, False, False, root / "tight", out) is None
    line = out.getvalue()
    assert line.count("\n") == 1 and "would not fit" in line and "replays the demos" in line
    assert not any((root / "tight").iterdir())


def test_an_interrupted_build_leaves_no_cache(demos, monkeypatch):
    root, d, houses = demos
    calls = []
    real = demo_frames.demo_frame

    def failing(*args):
        calls.append(1)
        if len(calls) > 5:
            raise KeyboardInterrupt
        return real(*args)

    monkeypatch.setattr(demo_frames, "demo_frame", failing)
    with pytest.raises(KeyboardInterrupt):
        frame_cache(
            d, houses, SIM, OBS_KEYS, False, False, root / "broken", io.StringIO(), progress=False
        )
    assert list((root / "broken").iterdir()) == []
    monkeypatch.setattr(demo_frames, "demo_frame", real)
    said = io.StringIO()
    made = frame_cache(
        d, houses, SIM, OBS_KEYS, False, False, root / "broken", said, progress=False
    )
    assert isinstance(made, FrameCache) and made.nbytes > 32 * 32 * 3 * d.offsets[-1]
    lines = said.getvalue().splitlines()  # what a log shows when the bar is off (no terminal)
    assert len(lines) == 2 and "rendering" in lines[0] and "made in" in lines[1]
    sample = demo_frames._sample_frame(d, houses, SIM, OBS_KEYS, False, False)
    assert demo_frames.cache_bytes(sample, int(d.offsets[-1])) == made.nbytes  # the estimate
