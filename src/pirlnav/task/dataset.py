"""Episode datasets in Habitat's ObjectNav json.gz layout (REFERENCE.md, Data formats).

A split folder holds `{split}.json.gz` (category maps, no episodes) and one
`content/{scene}.json.gz` per house with its episodes and `goals_by_category`, keyed
`"<scene basename>_<category>"`. Episodes are read from both places, as habitat-lab does.
"""

from __future__ import annotations

import gzip
import json
import os
import shutil
import tempfile
import zlib
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pirlnav.sim.categories import CATEGORY_ID, GOAL_CATEGORIES
from pirlnav.sim.house import House
from pirlnav.task.episodes import Episode, Goal, quaternion_to_yaw, yaw_to_quaternion


class DatasetError(ValueError):
    """An episode file is missing, unreadable or inconsistent; the message names the file."""


@dataclass
class EpisodeDataset:
    """Episodes and the goals they refer to, by `"<scene basename>_<category>"`."""

    episodes: list[Episode] = field(default_factory=list)
    goals_by_category: dict[str, list[Goal]] = field(default_factory=dict)

    def goals_of(self, episode: Episode) -> list[Goal]:
        """The goal instances of an episode's category in its scene."""
        return self.goals_by_category.get(goal_key(episode.scene_id, episode.object_category), [])

    @property
    def scenes(self) -> list[str]:
        """Scene ids in order of first appearance."""
        return list(dict.fromkeys(e.scene_id for e in self.episodes))


def goal_key(scene: str, category: str) -> str:
    """Habitat's goals_by_category key."""
    return f"{os.path.basename(scene)}_{category}"


def category_maps() -> dict:
    return {
        "category_to_task_category_id": {c: i for i, c in enumerate(GOAL_CATEGORIES)},
        "category_to_scene_annotation_category_id": {c: CATEGORY_ID[c] for c in GOAL_CATEGORIES},
    }


def _round(values, ndigits: int = 4) -> list[float]:
    return [round(float(v), ndigits) for v in values]


def goal_to_json(goal: Goal) -> dict:
    """Habitat ObjectGoal dict, view points facing the object."""
    vps = []
    for p, iou in zip(goal.view_points, goal.view_point_iou):
        dx, dz = goal.position[0] - p[0], goal.position[2] - p[2]
        yaw = float(np.arctan2(-dx, -dz))  # facing the object: forward (-sin, -cos) along (dx, dz)
        vps.append(
            {
                "agent_state": {"position": _round(p), "rotation": _round(yaw_to_quaternion(yaw))},
                "iou": round(float(iou), 4),
            }
        )
    return {
        "position": _round(goal.position),
        "radius": round(goal.radius, 4),
        "object_id": int(goal.object_id),
        "object_name": goal.object_name,
        "object_category": goal.object_category,
        "room_id": str(goal.room_id),
        "room_name": goal.room_name,
        "view_points": vps,
    }


def goal_from_json(d: dict) -> Goal:
    """Inverse of goal_to_json."""
    vps = d.get("view_points") or []
    return Goal(
        object_id=int(d["object_id"]),
        object_name=str(d.get("object_name", "")),
        object_category=str(d["object_category"]),
        position=np.asarray(d["position"], np.float64),
        radius=float(d.get("radius") or 0.0),
        room_id=int(d.get("room_id") or -1),
        room_name=str(d.get("room_name") or ""),
        view_points=np.asarray([v["agent_state"]["position"] for v in vps], np.float64).reshape(-1, 3),
        view_point_iou=np.asarray([v.get("iou", 1.0) for v in vps], np.float64),
    )


def episode_to_json(ep: Episode) -> dict:
    """Habitat ObjectGoalNavEpisode dict (goals empty: they come from goals_by_category)."""
    info = {"geodesic_distance": round(ep.geodesic_distance, 4),
            "euclidean_distance": round(ep.euclidean_distance, 4), **ep.info}  # fmt: skip
    return {
        "episode_id": ep.episode_id,
        "scene_id": ep.scene_id,
        "start_position": _round(ep.start_position),
        "start_rotation": _round(yaw_to_quaternion(ep.start_yaw), 6),
        "info": info,
        "goals": [],
        "start_room": ep.start_room,
        "shortest_paths": None,
        "object_category": ep.object_category,
    }


def episode_from_json(d: dict) -> Episode:
    """Inverse of episode_to_json; extra keys (e.g. `reference_replay`) are kept in `info`."""
    info = dict(d.get("info") or {})
    known = {"episode_id", "scene_id", "start_position", "start_rotation", "info", "goals",
             "start_room", "shortest_paths", "object_category"}  # fmt: skip
    extra = {k: v for k, v in d.items() if k not in known}
    return Episode(
        episode_id=str(d["episode_id"]),
        scene_id=str(d["scene_id"]),
        start_position=np.asarray(d["start_position"], np.float64),
        start_yaw=quaternion_to_yaw(d["start_rotation"]),
        object_category=str(d["object_category"]),
        geodesic_distance=float(info.pop("geodesic_distance", np.nan)),
        euclidean_distance=float(info.pop("euclidean_distance", np.nan)),
        start_room=d.get("start_room"),
        info={**info, **extra},
    )


def _write_json_gz(path: Path, obj: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with gzip.open(path, "wt", encoding="utf-8") as fh:
        json.dump(obj, fh, separators=(",", ":"))


def _read_json_gz(path: Path) -> dict:
    if not path.is_file():
        raise DatasetError(f"{path}: no such episode file")
    try:
        with gzip.open(path, "rt", encoding="utf-8") as fh:
            data = json.load(fh)
    except (OSError, EOFError, zlib.error, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise DatasetError(f"{path}: not a readable json.gz episode file ({err})") from None
    if not isinstance(data, dict) or "episodes" not in data:
        raise DatasetError(f"{path}: has no 'episodes' list")
    return data


def write_dataset(dataset: EpisodeDataset, folder: str | os.PathLike, split: str) -> Path:
    """Write a split folder atomically (built beside it, then renamed into place)."""
    folder = Path(folder)
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=folder.parent, prefix=f".{folder.name}."))
    try:
        _write_json_gz(tmp / f"{split}.json.gz", {"episodes": [], **category_maps(),
                                                  "goals_by_category": {}})  # fmt: skip
        for scene in dataset.scenes:
            base = os.path.basename(scene)
            goals = {k: [goal_to_json(g) for g in v] for k, v in dataset.goals_by_category.items()
                     if k.startswith(base + "_")}  # fmt: skip
            eps = [episode_to_json(e) for e in dataset.episodes if e.scene_id == scene]
            _write_json_gz(tmp / "content" / f"{base}.json.gz",
                           {"episodes": eps, "goals_by_category": goals, **category_maps()})  # fmt: skip
        old = None
        if folder.exists():
            old = folder.with_name(f".{folder.name}.old")
            shutil.rmtree(old, ignore_errors=True)
            os.replace(folder, old)
        os.replace(tmp, folder)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return folder / f"{split}.json.gz"


def _add(dataset: EpisodeDataset, data: dict, path: Path) -> None:
    try:
        for key, goals in (data.get("goals_by_category") or {}).items():
            dataset.goals_by_category[key] = [goal_from_json(g) for g in goals]
        dataset.episodes.extend(episode_from_json(e) for e in data["episodes"])
    except (KeyError, TypeError, ValueError) as err:
        raise DatasetError(f"{path}: malformed episode or goal ({type(err).__name__}: {err})") from None


def read_dataset(path: str | os.PathLike) -> EpisodeDataset:
    """Read `{split}.json.gz` (or its folder) and every `content/*.json.gz` beside it."""
    path = Path(path)
    if path.is_dir():
        tops = sorted(path.glob("*.json.gz"))
        if len(tops) != 1:
            raise DatasetError(f"{path}: expected one <split>.json.gz, found {len(tops)}")
        path = tops[0]
    dataset = EpisodeDataset()
    _add(dataset, _read_json_gz(path), path)
    for content in sorted((path.parent / "content").glob("*.json.gz")):
        _add(dataset, _read_json_gz(content), content)
    for ep in dataset.episodes:
        if ep.object_category not in GOAL_CATEGORIES:
            raise DatasetError(f"{path}: episode {ep.episode_id} has unknown category "
                               f"{ep.object_category!r}; known: {', '.join(GOAL_CATEGORIES)}")  # fmt: skip
        if not dataset.goals_of(ep):
            raise DatasetError(f"{path}: episode {ep.episode_id} has no goals for "
                               f"{goal_key(ep.scene_id, ep.object_category)}")  # fmt: skip
    return dataset


def dataset_from_houses(
    houses: Iterable[House],
    episodes_per_house: int = 20,
    categories: tuple[str, ...] | None = None,
) -> tuple[EpisodeDataset, list[House]]:
    """Episodes sampled in each house (ids numbered across houses) and the houses that have any.

    Uses Habitat's body and task defaults (SimConfig, TaskConfig); `categories` limits the
    goal categories.
    """
    from pirlnav.config import EpisodeConfig, SimConfig, TaskConfig
    from pirlnav.sim.navmesh import build_navgrid
    from pirlnav.task.episodes import house_episodes

    sim, task = SimConfig(), TaskConfig()
    cfg = EpisodeConfig(episodes_per_house=episodes_per_house)
    dataset, kept = EpisodeDataset(), []
    for house in houses:
        nav = build_navgrid(house, sim.agent_radius, sim.agent_height, sim.max_climb)
        eps, goals = house_episodes(house, nav, sim, task, cfg, len(dataset.episodes),
                                    categories=categories)  # fmt: skip
        if not eps:
            continue
        kept.append(house)
        dataset.episodes += eps
        for cat, cat_goals in goals.items():
            dataset.goals_by_category[goal_key(eps[0].scene_id, cat)] = cat_goals
    return dataset, kept
