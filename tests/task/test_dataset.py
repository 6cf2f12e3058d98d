"""Habitat json.gz layout: round trip, keys, and errors that name the file."""

import gzip
import json

import numpy as np
import pytest

from pirlnav.task.dataset import DatasetError, read_dataset, write_dataset


def test_round_trip(room_dataset, tmp_path):
    path = write_dataset(room_dataset, tmp_path / "val", "val")
    back = read_dataset(path)
    assert len(back.episodes) == len(room_dataset.episodes)
    for a, b in zip(room_dataset.episodes, back.episodes):
        assert a.episode_id == b.episode_id and a.scene_id == b.scene_id
        assert a.object_category == b.object_category
        assert np.allclose(a.start_position, b.start_position, atol=1e-4)
        assert abs(a.start_yaw - b.start_yaw) < 1e-5
        assert abs(a.geodesic_distance - b.geodesic_distance) < 1e-3
    for key, goals in room_dataset.goals_by_category.items():
        assert [g.object_id for g in back.goals_by_category[key]] == [g.object_id for g in goals]
        assert np.allclose(
            back.goals_by_category[key][0].view_points, goals[0].view_points, atol=1e-4
        )


def test_habitat_layout(room_dataset, tmp_path):
    write_dataset(room_dataset, tmp_path / "val", "val")
    with gzip.open(tmp_path / "val" / "val.json.gz", "rt") as fh:
        top = json.load(fh)
    assert top["episodes"] == []
    assert top["category_to_task_category_id"]["bed"] == 1
    scene = room_dataset.episodes[0].scene_id.rsplit("/", 1)[-1]
    with gzip.open(tmp_path / "val" / "content" / f"{scene}.json.gz", "rt") as fh:
        content = json.load(fh)
    ep = content["episodes"][0]
    for key in (
        "episode_id",
        "scene_id",
        "start_position",
        "start_rotation",
        "info",
        "goals",
        "object_category",
        "start_room",
        "shortest_paths",
    ):
        assert key in ep
    assert ep["goals"] == [] and len(ep["start_rotation"]) == 4
    goal = content["goals_by_category"][f"{scene}_bed"][0]
    for key in (
        "position",
        "radius",
        "object_id",
        "object_name",
        "object_category",
        "room_id",
        "room_name",
        "view_points",
    ):
        assert key in goal
    vp = goal["view_points"][0]
    assert set(vp) == {"agent_state", "iou"} and set(vp["agent_state"]) == {"position", "rotation"}


def test_corrupt_and_missing_files(room_dataset, tmp_path):
    path = write_dataset(room_dataset, tmp_path / "val", "val")
    with pytest.raises(DatasetError, match="no such episode file"):
        read_dataset(tmp_path / "nope.json.gz")
    content = next((tmp_path / "val" / "content").glob("*.json.gz"))
    content.write_bytes(content.read_bytes()[:40])
    with pytest.raises(DatasetError, match=str(content.name)):
        read_dataset(path)


def test_unknown_category_is_rejected(room_dataset, tmp_path):
    path = write_dataset(room_dataset, tmp_path / "val", "val")
    content = next((tmp_path / "val" / "content").glob("*.json.gz"))
    with gzip.open(content, "rt") as fh:
        data = json.load(fh)
    data["episodes"][0]["object_category"] = "unicorn"
    with gzip.open(content, "wt") as fh:
        json.dump(data, fh)
    with pytest.raises(DatasetError, match="unknown category 'unicorn'"):
        read_dataset(path)


def test_rewrite_keeps_old_dataset_on_failure(room_dataset, tmp_path):
    write_dataset(room_dataset, tmp_path / "val", "val")
    broken = type(room_dataset)(episodes=room_dataset.episodes + [None], goals_by_category={})
    with pytest.raises(AttributeError):  # the None episode fails while being written
        write_dataset(broken, tmp_path / "val", "val")
    assert len(read_dataset(tmp_path / "val").episodes) == len(room_dataset.episodes)
