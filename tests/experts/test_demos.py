"""SP expert, demo datasets (Habitat-Web layout, index, statistics), resumable collection and
replay."""

import gzip
import json

import numpy as np
import pytest

from pirlnav.cli import main
from pirlnav.config import EnvConfig, SimConfig
from pirlnav.experts.collect import collect_demos, run_expert
from pirlnav.experts.demos import (
    DemoFileError,
    demo_statistics,
    inflection_weights,
    load_demos,
    read_shard,
    turn_patterns,
)
from pirlnav.experts.replay import DemoReplayer, verify_replay
from pirlnav.sim.agent import ACTION_NAMES, MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT
from pirlnav.sim.generate import generate_house
from pirlnav.task.dataset import dataset_from_houses
from pirlnav.task.env import load_houses
from pirlnav.task.episodes import split_seeds


def episodes_in(preset, seeds, per_house=6):
    return dataset_from_houses((generate_house(preset, s) for s in seeds), per_house)


@pytest.mark.parametrize("preset", ["S", "M", "L"])
def test_sp_expert_succeeds_on_every_preset(preset):
    dataset, houses = episodes_in(preset, split_seeds("val", 3))
    demos = run_expert("sp", dataset, houses, SimConfig(height=8, width=8), num_envs=16)
    success = np.mean([d.success for d in demos])
    assert success >= 0.95, f"SP success {success:.2f} on {len(demos)} {preset} episodes"
    for d in demos:
        if d.success:
            assert d.actions[-1] == STOP and np.sum(d.actions == STOP) == 1


def test_inflection_weights_and_statistics():
    actions = np.array([1, 1, 2, 2, 2, 1, 0], np.uint8)
    w = inflection_weights(actions, 3.0)
    # Inflections: t=0 (no previous action), t=2 (1->2), t=5 (2->1), t=6 (1->0).
    assert w.tolist() == [3.0, 1.0, 3.0, 1.0, 1.0, 3.0, 3.0]
    # Two demos back to back: the second's first step is an inflection even if equal.
    both = np.concatenate([actions, [0, 0]]).astype(np.uint8)
    stats = demo_statistics(both, np.array([0, 7, 9]))
    assert stats["inflection_steps"] == 5 and stats["steps"] == 9
    assert stats["inflection_coefficient"] == pytest.approx(9 / 5)
    assert stats["action_histogram"]["STOP"] == 3 and stats["demos"] == 2


def test_turn_patterns_count_zigzags_and_reversals_within_demos():
    F, L, R, S = MOVE_FORWARD, TURN_LEFT, TURN_RIGHT, STOP
    # demo 1: F L F R (a zig-zag at t=0), then R L and L R (reversals at t=3 and t=4), S
    actions = np.array([F, L, F, R, L, R, S, L, F, L, F, F], np.uint8)
    got = turn_patterns(actions, np.array([0, 7, 12]))
    assert got["zigzag_share"] == pytest.approx(1 / 12)  # t=0 only
    assert got["reversal_share"] == pytest.approx(2 / 12)  # R L at t=3, L R at t=4
    # nothing counts across a demo boundary: F R | F L is no zig-zag, L | R no reversal
    assert turn_patterns(np.array([F, R, F, L], np.uint8), np.array([0, 2, 4])) == {
        "zigzag_share": 0.0,
        "reversal_share": 0.0,
    }
    assert turn_patterns(np.array([L, R], np.uint8), np.array([0, 1, 2]))["reversal_share"] == 0


@pytest.fixture(scope="module")
def sp_data(tmp_path_factory):
    root = tmp_path_factory.mktemp("demos")
    folder = collect_demos("sp", "train", "S", 12, root, per_house=5, progress=False)
    return root, folder


def test_dataset_round_trip_and_habitat_web_layout(sp_data):
    root, folder = sp_data
    demos = load_demos(folder)
    assert len(demos) == 12 and demos.meta["source"] == "sp"
    assert demos.meta["steps"] == len(demos.actions) and demos.meta["houses"] == [0, 1, 2]
    shards = [read_shard(p) for p in sorted((folder / "content").glob("*.json.gz"))]
    flat = np.concatenate([d.actions for s in shards for d in s.demos])
    assert np.array_equal(flat, demos.actions)
    with gzip.open(sorted((folder / "content").glob("*.json.gz"))[0], "rt") as fh:
        ep = json.load(fh)["episodes"][0]
    replay = ep["reference_replay"]
    # Habitat-Web's layout: a STOP copy of the first action's entry, then one entry per action,
    # the last being the agent's STOP (T + 1 entries; no second STOP copy).
    first = shards[0].demos[0]
    assert len(replay) == len(first.actions) + 1 and first.actions[-1] == STOP
    assert replay[0] == {**replay[1], "action": "STOP"}
    assert [s["action"] for s in replay[1:]] == [ACTION_NAMES[a] for a in first.actions]
    assert replay[-2]["action"] != "STOP"
    assert set(replay[1]["agent_state"]) == {"position", "rotation", "sensor_data"}


def test_replay_reproduces_trajectories(sp_data):
    root, folder = sp_data
    demos = load_demos(folder)
    houses = load_houses(demos.episodes, root / "houses")
    assert verify_replay(demos, houses, EnvConfig(num_envs=5)) == 12
    # Deterministic observations: two replays give the same frames.
    frames = []
    for _ in range(2):
        rep = DemoReplayer(demos, houses, EnvConfig(num_envs=3, sim=SimConfig(height=16, width=16)))
        frames.append([rep.step()[0]["rgb"].copy() for _ in range(10)])
    assert all(np.array_equal(a, b) for a, b in zip(*frames, strict=True))


def test_collection_resumes(sp_data, tmp_path):
    folder = collect_demos("sp", "train", "S", 5, tmp_path, per_house=5, progress=False)
    first = (folder / "content" / "S-000000.json.gz").read_bytes()
    folder = collect_demos("sp", "train", "S", 10, tmp_path, per_house=5, progress=False)
    assert (folder / "content" / "S-000000.json.gz").read_bytes() == first  # not redone
    assert len(load_demos(folder)) == 10 and load_demos(folder).meta["houses"] == [0, 1]


def test_bad_demos_are_clear_errors(sp_data, tmp_path, capsys):
    root, folder = sp_data
    demos = load_demos(folder)
    houses = load_houses(demos.episodes, root / "houses")
    # A demo cut short does not end its episode when replayed.
    cut = load_demos(folder)
    cut.actions = cut.actions.copy()
    cut.actions[cut.offsets[1] - 1] = TURN_LEFT  # first demo no longer calls STOP at its end
    with pytest.raises(DemoFileError, match="does not replay"):
        verify_replay(cut, houses, EnvConfig(num_envs=2))
    bad = load_demos(folder)
    bad.actions = bad.actions.copy()
    bad.actions[0] = 9
    with pytest.raises(DemoFileError, match="not an action"):
        DemoReplayer(bad, houses)
    # Truncated files: the index and a shard.
    index = (folder / "index.npz").read_bytes()
    try:
        (folder / "index.npz").write_bytes(index[:100])
        with pytest.raises(DemoFileError, match="index.npz"):
            load_demos(folder)
        with pytest.raises(SystemExit) as exc:
            main(["demos", "stats", str(folder)])
        assert exc.value.code == 2 and "index.npz" in capsys.readouterr().err
    finally:
        (folder / "index.npz").write_bytes(index)
    shard = next((folder / "content").glob("*.json.gz"))
    raw = shard.read_bytes()
    try:
        shard.write_bytes(raw[: len(raw) // 2])
        with pytest.raises(DemoFileError, match=shard.name):
            read_shard(shard)
    finally:
        shard.write_bytes(raw)
    assert MOVE_FORWARD in demos.actions


def test_cli_demos_and_stats(tmp_path, capsys):
    main(["demos", "--data-dir", str(tmp_path), "--source", "sp", "--num", "4", "--per-house", "4"])
    folder = tmp_path / "demos" / "v2" / "sp" / "S" / "train"
    main(["demos", "stats", str(folder)])
    out = capsys.readouterr().out
    assert "4 sp demos" in out and "inflection coefficient" in out
    png = tmp_path / "demo.png"
    main(
        ["show", str(folder), "--data-dir", str(tmp_path), "--resolution", "16", "--out", str(png)]
    )
    assert png.read_bytes()[:4] == b"\x89PNG"
    with pytest.raises(SystemExit) as exc:
        main(["demos", "--data-dir", str(tmp_path), "--source", "teleop"])
    assert exc.value.code == 2 and "unknown demo source" in capsys.readouterr().err


def test_check_finds_a_content_file_that_disagrees_with_the_index(sp_data, tmp_path, capsys):
    import shutil

    root, folder = sp_data
    copy = tmp_path / "train"
    shutil.copytree(folder, copy)
    main(["demos", "check", str(copy)])
    assert "agree on all 12 demos" in capsys.readouterr().out
    shard = sorted((copy / "content").glob("*.json.gz"))[1]
    with gzip.open(shard, "rt") as fh:
        data = json.load(fh)
    ep = data["episodes"][0]
    ep["reference_replay"] = ep["reference_replay"][:-3]  # a demo cut short
    shard.write_bytes(gzip.compress(json.dumps(data).encode()))
    with pytest.raises(SystemExit) as exc:
        main(["demos", "check", str(copy)])
    err = capsys.readouterr().err.strip()
    assert exc.value.code == 2 and len(err.splitlines()) == 1
    assert shard.name in err and f"'{ep['episode_id']}')" in err and "lengths" in err
    # stats alone reads the index, as BC does; check reads both
    main(["demos", "stats", str(copy)])
    assert "inflection coefficient" in capsys.readouterr().out
    shard.write_bytes(shard.read_bytes()[:50])  # a corrupt shard: one line, exit 2
    with pytest.raises(SystemExit) as exc:
        main(["demos", "check", str(copy)])
    err = capsys.readouterr().err.strip()
    assert exc.value.code == 2 and len(err.splitlines()) == 1 and shard.name in err


def test_fe_style_is_recorded_and_a_dataset_is_completed_only_in_its_style(tmp_path, capsys):
    d = ["demos", "--data-dir", str(tmp_path), "--source", "fe", "--per-house", "2", "--envs", "2"]
    main([*d, "--num", "2", "--fe-style", "smooth"])
    folder = tmp_path / "demos" / "v2" / "fe" / "S" / "train"
    meta = json.loads((folder / "meta.json").read_text())
    assert meta["fe_style"] == "smooth" and meta["demos"] == 2
    index = (folder / "index.npz").read_bytes()
    with pytest.raises(SystemExit) as exc:
        main([*d, "--num", "4"])  # the default style is v2's, stairs
    err = capsys.readouterr().err.strip()
    assert exc.value.code == 2 and len(err.splitlines()) == 1 and "--fe-style smooth" in err
    assert (folder / "index.npz").read_bytes() == index
    with pytest.raises(SystemExit) as exc:
        main([*d, "--num", "4", "--fe-style", "diagonal"])
    assert exc.value.code == 2 and "--fe-style" in capsys.readouterr().err
    from pirlnav.cli import build_parser
    from pirlnav.experts.frontier import FE_STYLES

    demos_parser = build_parser()._subparsers._group_actions[0].choices["demos"]
    style = next(a for a in demos_parser._actions if a.dest == "fe_style")
    assert set(style.choices) == set(FE_STYLES)  # the flag offers every style, no other


def test_joined_demos_of_two_presets_replay_and_keep_their_parts(sp_data):
    from pirlnav.experts.demos import load_demo_folders
    from pirlnav.task.dataset import DatasetError, join_datasets

    root, s_folder = sp_data
    m_folder = collect_demos("sp", "train", "M", 3, root, per_house=3, progress=False)
    s, m = load_demos(s_folder), load_demos(m_folder)
    joined = load_demo_folders([s_folder, m_folder])
    assert len(joined) == len(s) + len(m) == 15 and joined.meta["demos"] == 15
    assert np.array_equal(joined.actions, np.concatenate([s.actions, m.actions]))
    assert np.array_equal(joined.actions_of(12), m.actions_of(0))  # offsets shifted
    for i, (d, j) in enumerate(((s, 11), (m, 2))):  # poses too: positions hold T + 1 per demo
        got = joined.poses_of(12 + j if i else j)
        assert all(np.array_equal(a, b) for a, b in zip(got, d.poses_of(j), strict=True))
    assert [p["folder"] for p in joined.meta["parts"]] == [str(s_folder), str(m_folder)]
    assert joined.meta["source"] == "sp" and load_demo_folders(s_folder).meta == s.meta
    houses = load_houses(joined.episodes, root / "houses")
    assert verify_replay(joined, houses, EnvConfig(num_envs=4)) == 15  # S and M in one replay
    key = next(iter(s.episodes.goals_by_category))
    other = type(s.episodes)([], {key: s.episodes.goals_by_category[key][:0]})
    with pytest.raises(DatasetError, match="different goals"):
        join_datasets([s.episodes, other])
