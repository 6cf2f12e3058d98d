"""The stairs probe: teacher-forced replay of demos that change storey, split by where each
step is (start storey, near the flight, on it, goal storey)."""

import numpy as np
import pytest
import torch

from pirlnav.cli import main
from pirlnav.config import SimConfig
from pirlnav.evaluate.stairs import PROBE_PHASES, demo_phases, stairs_probe
from pirlnav.experts.collect import run_expert
from pirlnav.experts.demos import Shard, load_demos, write_index, write_shard
from pirlnav.policy.config import preset
from pirlnav.policy.net import ObjectNavPolicy
from pirlnav.sim.agent import ACTION_NAMES
from pirlnav.sim.generate import load_or_generate
from pirlnav.task.dataset import dataset_from_houses
from pirlnav.task.episodes import scene_name, split_seeds


@pytest.fixture(scope="module")
def stair_data(tmp_path_factory):
    """(data dir with houses/, SP demo folder, demos, houses): 12 SP demos in each of two
    two-storey M houses, some of which change storey."""
    data = tmp_path_factory.mktemp("stairs")
    houses = []
    for seed in split_seeds("val", 100):
        house = load_or_generate(data / "houses", "M", seed, version=2)
        if house.num_storeys == 2:
            houses.append(house)
        if len(houses) == 2:
            break
    dataset, houses = dataset_from_houses(houses, 12)
    demos = run_expert("sp", dataset, houses, SimConfig(height=8, width=8), num_envs=8)
    folder = data / "demos"
    shards = []
    for house in houses:
        mine = [d for d in demos if scene_name(d.episode.scene_id) == house.name]
        goals = {k: v for k, v in dataset.goals_by_category.items() if house.name in k}
        shards.append(Shard(house.name, house.seed, mine, goals, len(mine)))
        write_shard(folder, shards[-1])
    write_index(folder, "val", "sp", shards, {"preset": "M", "resolution": 8})
    return data, folder, load_demos(folder), houses


@pytest.fixture(scope="module")
def stair_demos(stair_data):
    return stair_data[2], stair_data[3]


def test_probe_counts_every_step_of_every_climb_in_its_phase(stair_demos):
    demos, houses = stair_demos
    phases = demo_phases(demos, {h.name: h for h in houses})
    assert phases, "no SP demo changes storey in two two-storey houses"
    policy = ObjectNavPolicy(preset("tiny"), torch.Generator().manual_seed(0)).eval()
    r = stairs_probe(policy, demos, houses, num_envs=3)
    assert r["demos"] == len(phases)
    # The expert's actions per phase, counted straight from the demos, are what the replay saw.
    want = np.zeros((len(PROBE_PHASES), len(ACTION_NAMES)))
    for i, (phase, _) in phases.items():
        np.add.at(want, (phase, demos.actions_of(i)), 1)
    for j, name in enumerate(PROBE_PHASES):
        got = r["phases"][name]
        assert got["steps"] == want[j].sum()
        if got["steps"]:
            assert list(got["expert"].values()) == pytest.approx(want[j] / want[j].sum(), abs=1e-4)
            assert sum(got["policy"].values()) == pytest.approx(1.0, abs=1e-3)
            assert 0 <= got["agreement"] <= 1 and got["steps_left"] >= 1
    assert r["phases"]["on the flight"]["steps"] > 0 and r["phases"]["goal storey"]["steps"] > 0
    assert sum(b["steps"] for b in r["climb"]) == r["phases"]["on the flight"]["steps"]
    # On the flight the expert walks: mostly MOVE_FORWARD.
    assert r["phases"]["on the flight"]["expert"]["MOVE_FORWARD"] > 0.6


def test_agreement_stairs_cli(stair_data, capsys, tmp_path):
    data, folder, _, _ = stair_data
    main(
        [
            "bc",
            "--demos",
            str(folder),
            "--data-dir",
            str(tmp_path),
            "--steps",
            "64",
            "--envs",
            "2",
            "--max-updates",
            "1",
            "--name",
            "probe",
        ]
    )
    capsys.readouterr()
    out_json = tmp_path / "probe.json"
    main(
        [
            "agreement",
            str(tmp_path / "runs" / "probe"),
            "--demos",
            str(folder),
            "--data-dir",
            str(data),
            "--envs",
            "4",
            "--stairs",
            "--out",
            str(out_json),
        ]
    )
    out = capsys.readouterr().out
    assert "stairs probe:" in out and "on the flight" in out and "by share of the rise" in out
    import json

    saved = json.loads(out_json.read_text())
    assert saved["stairs"]["phases"]["on the flight"]["steps"] > 0
    assert 0 <= saved["agreement"]["accuracy"] <= 1


def test_demos_stairs_keeps_exactly_the_storey_changing_demos(stair_data, capsys, tmp_path):
    data, folder, demos, houses = stair_data
    by_name = {h.name: h for h in houses}
    want = []
    for i, ep in enumerate(demos.episodes.episodes):
        house, pos = by_name[scene_name(ep.scene_id)], demos.poses_of(i)[0]
        if house.storey_at(pos[0, 1]) != house.storey_at(pos[-1, 1]):
            want.append((ep.scene_id, ep.episode_id))
    assert 0 < len(want) < len(demos)
    out = tmp_path / "stairs"
    main(["demos", "stairs", str(folder), "--out", str(out), "--data-dir", str(data)])
    assert f"{len(want)} demos of" in capsys.readouterr().out
    got = load_demos(out)
    assert [(e.scene_id, e.episode_id) for e in got.episodes.episodes] == want
    assert got.meta["storey_changing_of"] == str(folder)
    main(["demos", "check", str(out)])  # content and index agree
    assert f"agree on all {len(want)} demos" in capsys.readouterr().out
    with pytest.raises(SystemExit) as exc:
        main(["demos", "stairs", str(folder), "--data-dir", str(data)])
    assert exc.value.code == 2 and "--out" in capsys.readouterr().err


def test_write_first_demos_keeps_the_first_n(stair_data, tmp_path):
    from pirlnav.experts.demos import write_first_demos

    _, folder, demos, _ = stair_data
    got = load_demos(write_first_demos(folder, tmp_path / "first", 15))
    assert [e.episode_id for e in got.episodes.episodes] == [
        e.episode_id for e in demos.episodes.episodes[:15]
    ]
    assert np.array_equal(got.actions, demos.actions[: demos.offsets[15]])
    assert got.meta["first"] == 15
