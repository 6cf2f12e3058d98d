"""Real Habitat files, hand-made in habitat's exact layout: HM3D ids, nulls, extra keys, goals
inside episodes. Read -> write gives the same JSON back; write -> read -> write the same bytes."""

import copy
import gzip
import json

import numpy as np
import pytest

from pirlnav.task.dataset import DatasetError, quaternion_json, read_dataset, write_dataset

SCENE = "hm3d/val/00800-TEEsavR23oF/TEEsavR23oF.basis.glb"
CONFIG = "./data/scene_datasets/hm3d/hm3d_annotated_basis.scene_dataset_config.json"
MAPS = {
    "category_to_task_category_id": {
        "chair": 0,
        "bed": 1,
        "plant": 2,
        "toilet": 3,
        "tv_monitor": 4,
        "sofa": 5,
    },
    "category_to_scene_annotation_category_id": {
        "chair": 0,
        "bed": 1,
        "plant": 2,
        "toilet": 3,
        "tv_monitor": 4,
        "sofa": 5,
    },
}


def hm3d_goal(object_id, category="chair", name_id=True):
    g = {
        "position": [1.25, 0.5, -3.0],
        "radius": None,
        "object_id": object_id,
        "object_name": f"{category}_{object_id}",
        "object_category": category,
        "room_id": None,
        "room_name": None,
        "view_points": [
            {
                "agent_state": {
                    "position": [1.0, 0.0, -2.0],
                    "rotation": [0.0, 0.382683, 0.0, 0.92388],
                },
                "iou": 0.31,
            }
        ],
    }
    if name_id:
        g["object_name_id"] = 7
    return g


def hm3d_episode(episode_id, category="chair"):
    return {
        "episode_id": episode_id,
        "scene_id": SCENE,
        "scene_dataset_config": CONFIG,
        "additional_obj_config_paths": [],
        "start_position": [-0.123456789, 0.0, 2.5],
        "start_rotation": [0, 0.9659258, 0, -0.2588190],
        "info": {
            "geodesic_distance": 6.123456,
            "euclidean_distance": 4.5,
            "closest_goal_object_id": 123,
        },
        "goals": [],
        "start_room": None,
        "shortest_paths": None,
        "object_category": category,
    }


def write_gz(path, obj):
    path.parent.mkdir(parents=True, exist_ok=True)
    with gzip.open(path, "wt", encoding="utf-8") as fh:
        json.dump(obj, fh)


def read_gz(path):
    with gzip.open(path, "rt", encoding="utf-8") as fh:
        return json.load(fh)


@pytest.fixture
def hm3d_split(tmp_path):
    """An HM3D-style val folder: split file, one content file named after the scene."""
    content = {
        "episodes": [hm3d_episode("0"), hm3d_episode("1", "bed")],
        "goals_by_category": {
            "TEEsavR23oF.basis.glb_chair": [hm3d_goal(123), hm3d_goal("chair_x9", name_id=False)],
            "TEEsavR23oF.basis.glb_bed": [hm3d_goal(55, "bed")],
        },
        **MAPS,
        "an_extra_key": {"kept": True},
    }
    write_gz(tmp_path / "val" / "val.json.gz", {"episodes": [], **MAPS})
    write_gz(tmp_path / "val" / "content" / "TEEsavR23oF.json.gz", content)
    return tmp_path / "val", content


def test_hm3d_file_reads_with_its_ids_and_nulls(hm3d_split):
    folder, _ = hm3d_split
    ds = read_dataset(folder)
    assert [e.episode_id for e in ds.episodes] == ["0", "1"]
    chairs = ds.goals_of(ds.episodes[0])
    assert [g.object_id for g in chairs] == [123, "chair_x9"]
    assert chairs[0].room_id == -1 and chairs[0].radius == 0.0
    assert abs(ds.episodes[0].start_yaw - np.deg2rad(-150)) < 1e-5


def test_hm3d_round_trip_keeps_every_field(hm3d_split, tmp_path):
    folder, content = hm3d_split
    write_dataset(read_dataset(folder), tmp_path / "out", "val")
    out = tmp_path / "out"
    assert sorted(p.name for p in (out / "content").iterdir()) == ["TEEsavR23oF.json.gz"]
    assert read_gz(out / "content" / "TEEsavR23oF.json.gz") == content
    assert read_gz(out / "val.json.gz") == {"episodes": [], **MAPS}
    # and again: the same bytes
    write_dataset(read_dataset(out), tmp_path / "again", "val")
    for name in ("val.json.gz", "content/TEEsavR23oF.json.gz"):
        assert read_gz(tmp_path / "again" / name) == read_gz(out / name)
        assert gzip.decompress((tmp_path / "again" / name).read_bytes()) == gzip.decompress(
            (out / name).read_bytes()
        )


def test_a_changed_field_is_written_and_the_rest_kept(hm3d_split, tmp_path):
    folder, content = hm3d_split
    ds = read_dataset(folder)
    ds.episodes[0].start_position = np.array([5.0, 0.0, 5.0])
    write_dataset(ds, tmp_path / "out", "val")
    ep = read_gz(tmp_path / "out" / "content" / "TEEsavR23oF.json.gz")["episodes"][0]
    assert ep["start_position"] == [5.0, 0.0, 5.0]
    assert {k: v for k, v in ep.items() if k != "start_position"} == {
        k: v for k, v in content["episodes"][0].items() if k != "start_position"
    }


def test_goals_inside_episodes_and_no_object_category(tmp_path):
    """habitat regroups goals written inside episodes and takes the category from goals[0]."""
    ep = hm3d_episode("3")
    del ep["object_category"]
    ep["goals"] = [hm3d_goal(9)]
    content = {"episodes": [ep], **MAPS}
    write_gz(tmp_path / "v" / "v.json.gz", {"episodes": [], **MAPS})
    write_gz(tmp_path / "v" / "content" / "TEEsavR23oF.json.gz", content)
    ds = read_dataset(tmp_path / "v")
    assert ds.episodes[0].object_category == "chair"
    assert [g.object_id for g in ds.goals_of(ds.episodes[0])] == [9]
    write_dataset(ds, tmp_path / "out", "v")
    assert read_gz(tmp_path / "out" / "content" / "TEEsavR23oF.json.gz") == content


def test_a_file_without_goals_names_the_episode(tmp_path):
    content = {"episodes": [hm3d_episode("4")], **MAPS}
    write_gz(tmp_path / "v" / "v.json.gz", {"episodes": [], **MAPS})
    write_gz(tmp_path / "v" / "content" / "TEEsavR23oF.json.gz", content)
    with pytest.raises(
        DatasetError, match="episode 4 has no goals for TEEsavR23oF.basis.glb_chair"
    ):
        read_dataset(tmp_path / "v")


def test_project_quaternions_are_unit_length():
    for yaw in np.linspace(-np.pi, np.pi, 721):
        assert abs(np.linalg.norm(quaternion_json(yaw)) - 1.0) < 2e-6


def test_project_files_round_trip_to_the_same_bytes(room_dataset, tmp_path):
    write_dataset(room_dataset, tmp_path / "a", "val")
    write_dataset(read_dataset(tmp_path / "a"), tmp_path / "b", "val")
    for p in sorted((tmp_path / "a").rglob("*.json.gz")):
        q = tmp_path / "b" / p.relative_to(tmp_path / "a")
        assert gzip.decompress(p.read_bytes()) == gzip.decompress(q.read_bytes()), p.name


def test_raw_dicts_are_not_shared_with_the_caller(hm3d_split, tmp_path):
    folder, content = hm3d_split
    ds = read_dataset(folder)
    before = copy.deepcopy(ds.episodes[0].raw)
    write_dataset(ds, tmp_path / "out", "val")
    assert ds.episodes[0].raw == before


def test_other_categories_are_refused_unless_asked(tmp_path):
    ep = hm3d_episode("5", "couch")
    content = {
        "episodes": [ep],
        "goals_by_category": {"TEEsavR23oF.basis.glb_couch": [hm3d_goal(3, "couch")]},
        **MAPS,
    }
    write_gz(tmp_path / "v" / "v.json.gz", {"episodes": [], **MAPS})
    write_gz(tmp_path / "v" / "content" / "TEEsavR23oF.json.gz", content)
    with pytest.raises(DatasetError, match="unknown category 'couch'"):
        read_dataset(tmp_path / "v")
    ds = read_dataset(tmp_path / "v", check_categories=False)
    write_dataset(ds, tmp_path / "out", "v")
    assert read_gz(tmp_path / "out" / "content" / "TEEsavR23oF.json.gz") == content
