"""Habitat-Web / PIRLNav demo files as they are (HM3D's `agent_state: null`, no `pirlnav`
block, category maps and extra keys), the project's older T + 2 layout, and `demos stats`."""

import gzip
import json

import numpy as np
import pytest

from pirlnav.cli import main
from pirlnav.experts.demos import (
    DemoFileError,
    read_habitat_demos,
    read_shard,
    write_shard,
)
from pirlnav.sim.agent import LOOK_DOWN, MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT

SCENE = "hm3d/train/00006-HkseAnWCgqk/HkseAnWCgqk.basis.glb"
MAPS = {
    "category_to_task_category_id": {"chair": 0, "bed": 1},
    "category_to_scene_annotation_category_id": {"chair": 3, "bed": 11},
}
GOAL = {
    "position": [1.0, 0.2, -1.5],
    "radius": None,
    "object_id": 41,
    "object_name": "chair_41",
    "object_name_id": 12,
    "object_category": "chair",
    "room_id": None,
    "room_name": None,
    "view_points": [
        {"agent_state": {"position": [1.0, 0.0, -0.5], "rotation": [0, 0, 0, 1]}, "iou": 0.2}
    ],
}


def step(action, state=None):
    return {"action": action, "agent_state": state}


def hm3d_demo(episode_id, actions):
    """As Habitat-Web writes it: a STOP copy of the first entry, the human's actions (none of
    them STOP), then a STOP copy of the last; HM3D's files carry no agent state."""
    return {
        "episode_id": episode_id,
        "scene_id": SCENE,
        "start_position": [0.5, 0.0, 1.0],
        "start_rotation": [0, 0, 0, 1],
        "info": {"geodesic_distance": 3.2, "euclidean_distance": 2.0},
        "goals": [],
        "start_room": None,
        "shortest_paths": None,
        "object_category": "chair",
        "reference_replay": [step("STOP")] + [step(a) for a in actions] + [step("STOP")],
        "is_thda": False,
        "scene_dataset": "hm3d",
        "scene_dataset_config": (
            "./data/scene_datasets/hm3d/hm3d_annotated_basis.scene_dataset_config.json"
        ),
        "additional_obj_config_paths": [],
        "attempts": 1,
    }


@pytest.fixture
def hm3d_file(tmp_path):
    data = {
        "episodes": [
            hm3d_demo("7", ["TURN_LEFT", "MOVE_FORWARD", "MOVE_FORWARD"]),
            hm3d_demo("8", ["LOOK_DOWN", "TURN_RIGHT", "MOVE_FORWARD"]),
        ],
        **MAPS,
        "goals_by_category": {"HkseAnWCgqk.basis.glb_chair": [GOAL]},
    }
    path = tmp_path / "hd" / "content" / "HkseAnWCgqk.json.gz"
    path.parent.mkdir(parents=True)
    path.write_bytes(gzip.compress(json.dumps(data).encode()))
    return path, data


def test_hm3d_demo_file_reads_as_demos(hm3d_file):
    path, _ = hm3d_file
    shard = read_shard(path)
    assert shard.seed == -1 and shard.attempted == 2
    first = shard.demos[0]
    assert first.actions.tolist() == [TURN_LEFT, MOVE_FORWARD, MOVE_FORWARD, STOP]
    assert shard.demos[1].actions.tolist() == [LOOK_DOWN, TURN_RIGHT, MOVE_FORWARD, STOP]
    assert np.allclose(first.positions[0], [0.5, 0.0, 1.0]) and np.isnan(first.positions[1:]).all()
    demos = read_habitat_demos(path.parent.parent)
    assert len(demos) == 2 and demos.meta["steps"] == 8
    assert demos.meta["action_histogram"]["MOVE_FORWARD"] == 3


def test_hm3d_demo_file_round_trips(hm3d_file, tmp_path):
    path, data = hm3d_file
    write_shard(tmp_path / "out", read_shard(path))
    with gzip.open(tmp_path / "out" / "content" / path.name, "rt") as fh:
        assert json.load(fh) == data


def test_older_project_layout_is_still_read(hm3d_file, tmp_path):
    """Before the Habitat-Web layout the project wrote a second STOP copy at the end."""
    path, data = hm3d_file
    ep = data["episodes"][0]
    state = {"position": [0.5, 0.0, 1.0], "rotation": [0, 0, 0, 1], "sensor_data": {}}
    ep["reference_replay"] = [
        step("STOP", state),
        step("TURN_LEFT", state),
        step("STOP", state),
        step("STOP", state),
    ]
    ep["info"]["success"] = True
    old = {
        "episodes": [ep],
        "goals_by_category": data["goals_by_category"],
        "pirlnav": {"seed": 3, "attempted": 5},
    }
    path.write_bytes(gzip.compress(json.dumps(old).encode()))
    shard = read_shard(path)
    assert shard.seed == 3 and shard.demos[0].actions.tolist() == [TURN_LEFT, STOP]
    assert shard.demos[0].success
    write_shard(tmp_path / "out", shard)  # written again in the Habitat-Web layout
    new = read_shard(tmp_path / "out" / "content" / path.name)
    assert new.demos[0].actions.tolist() == [TURN_LEFT, STOP]
    with gzip.open(tmp_path / "out" / "content" / path.name, "rt") as fh:
        top = json.load(fh)
    assert [s["action"] for s in top["episodes"][0]["reference_replay"]] == [
        "STOP",
        "TURN_LEFT",
        "STOP",
    ]
    assert top["pirlnav"]["reference_replay"] == "habitat-web"


def test_unknown_action_names_the_file(hm3d_file):
    path, data = hm3d_file
    data["episodes"][0]["reference_replay"][1]["action"] = "GRAB_RELEASE"
    path.write_bytes(gzip.compress(json.dumps(data).encode()))
    with pytest.raises(DemoFileError, match=f"{path.name}.*unknown action"):
        read_shard(path)


def test_cli_stats_of_a_habitat_web_file(hm3d_file, capsys):
    path, _ = hm3d_file
    main(["demos", "stats", str(path)])
    out = capsys.readouterr().out
    assert "2 Habitat-Web demos in 1 file(s), 1 scenes" in out
    assert "MOVE_FORWARD 37.5%" in out and "STOP 25.0%" in out
    # 8 steps; inflections: demo 7 (2 1 1 0) has 3, demo 8 (5 3 1 0) has 4: 8 / 7
    assert "inflection coefficient 1.1429 (7 inflection steps)" in out
    assert "0 demos over PIRLNav's limit" in out
    assert "cannot be replayed here" in out and SCENE in out


def test_cli_stats_of_a_corrupt_file_is_one_line(hm3d_file, capsys):
    path, _ = hm3d_file
    path.write_bytes(path.read_bytes()[:30])
    with pytest.raises(SystemExit) as exc:
        main(["demos", "stats", str(path)])
    err = capsys.readouterr().err.strip()
    assert exc.value.code == 2 and len(err.splitlines()) == 1 and path.name in err


def test_a_malformed_episode_is_one_error_naming_the_file_once(hm3d_file):
    path, data = hm3d_file
    del data["episodes"][1]["episode_id"]
    path.write_bytes(gzip.compress(json.dumps(data).encode()))
    with pytest.raises(DemoFileError) as err:
        read_shard(path)
    assert str(err.value).count(path.name) == 1 and "episode_id" in str(err.value)
