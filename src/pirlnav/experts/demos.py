"""Demonstration datasets: Habitat-Web episodes with `reference_replay`, plus a fast index.

A dataset folder (`data/demos/{source}/{split}/`) holds
- `{split}.json.gz` and `content/{scene}.json.gz`: Habitat's ObjectNav layout, each episode
  carrying `reference_replay` as PIRLNav loads it (REFERENCE.md): a first step copying the start
  with action STOP, one step per action with the pose after it, and a last step copying the
  final pose with action STOP;
- `index.npz`: every demo's actions, poses and episode fields as flat arrays, so training
  never parses the JSON;
- `goals.json.gz`: the goals the episodes refer to;
- `meta.json`: source, split, size, house seeds and the statistics BC needs.
Only actions matter for training: observations come from replaying them (experts/replay.py).
"""

from __future__ import annotations

import gzip
import json
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pirlnav.atomic import atomic_path, write_bytes_atomic
from pirlnav.sim.agent import ACTION_NAMES, STOP
from pirlnav.sim.categories import GOAL_CATEGORIES
from pirlnav.task.dataset import (
    EpisodeDataset,
    category_maps,
    episode_from_json,
    episode_to_json,
    goal_from_json,
    goal_to_json,
)
from pirlnav.task.episodes import Episode, quaternion_to_yaw, yaw_to_quaternion

SOURCES = ("sp", "fe", "hd")
"""Demonstration sources: shortest paths, frontier exploration, human (`pirlnav teleop`)."""
MAX_DEMO_STEPS = 500  # REFERENCE.md: PIRLNav drops demos longer than 500 steps


class DemoFileError(ValueError):
    """A demo dataset file is missing, corrupt or inconsistent; the message names the file."""


def demo_meta(folder: str | os.PathLike) -> dict:
    """A demo dataset's meta.json ({} when the folder has none yet)."""
    meta = Path(folder) / "meta.json"
    return json.loads(meta.read_text()) if meta.exists() else {}


@dataclass
class Demo:
    """One demonstration: an episode and the actions taken, with the pose after each."""

    episode: Episode
    actions: np.ndarray
    """uint8 (T,): action ids."""
    positions: np.ndarray
    """float32 (T + 1, 3): start pose, then the pose after each action."""
    yaws: np.ndarray
    """float32 (T + 1,)."""
    success: bool


@dataclass
class DemoDataset:
    """Demos as flat arrays (demo i's actions are actions[offsets[i]:offsets[i + 1]])."""

    episodes: EpisodeDataset
    actions: np.ndarray
    offsets: np.ndarray
    positions: np.ndarray
    """float32 (sum (T + 1), 3); demo i's are positions[offsets[i] + i : offsets[i + 1] + i + 1]."""
    yaws: np.ndarray
    success: np.ndarray
    meta: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.offsets) - 1

    def actions_of(self, i: int) -> np.ndarray:
        """Actions of demo i."""
        return self.actions[self.offsets[i] : self.offsets[i + 1]]

    def poses_of(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """(positions (T + 1, 3), yaws (T + 1,)) of demo i."""
        a, b = self.offsets[i] + i, self.offsets[i + 1] + i + 1
        return self.positions[a:b], self.yaws[a:b]


def inflection_weights(actions: np.ndarray, coef: float) -> np.ndarray:
    """Per-step BC weights: `coef` where the action differs from the previous one, else 1.

    The first step of a demo counts as an inflection (there is no previous action). Unlike
    the public PIRLNav code, the flag sits on the step whose label changed, not one later.
    """
    actions = np.asarray(actions)
    change = np.ones(len(actions), bool)
    change[1:] = actions[1:] != actions[:-1]
    return np.where(change, coef, 1.0)


def demo_statistics(actions: np.ndarray, offsets: np.ndarray) -> dict:
    """Steps, action histogram and the inflection coefficient (all steps / inflection steps)."""
    n = len(actions)
    starts = np.zeros(n, bool)
    starts[offsets[:-1][offsets[:-1] < n]] = True
    change = starts.copy()
    change[1:] |= actions[1:] != actions[:-1]
    lengths = np.diff(offsets)
    hist = np.bincount(actions, minlength=len(ACTION_NAMES)).tolist() if n else [0] * 6
    return {
        "demos": int(len(lengths)),
        "steps": int(n),
        "mean_length": float(lengths.mean()) if len(lengths) else 0.0,
        "action_histogram": dict(zip(ACTION_NAMES, hist, strict=True)),
        "inflection_steps": int(change.sum()),
        "inflection_coefficient": float(n / max(int(change.sum()), 1)),
    }


def reference_replay(demo: Demo) -> list[dict]:
    """The Habitat-Web `reference_replay` of a demo (see the module docstring)."""

    def step(action: int, t: int) -> dict:
        return {
            "action": ACTION_NAMES[action],
            "agent_state": {
                "position": [round(float(v), 4) for v in demo.positions[t]],
                "rotation": [round(v, 6) for v in yaw_to_quaternion(float(demo.yaws[t]))],
                "sensor_data": {},
            },
        }

    T = len(demo.actions)
    return [step(STOP, 0)] + [step(int(a), t + 1) for t, a in enumerate(demo.actions)] + [
        step(STOP, T)
    ]


def actions_from_replay(replay: list[dict], where: str) -> np.ndarray:
    """Action ids of a `reference_replay` (its first and last copies dropped)."""
    ids = {name: i for i, name in enumerate(ACTION_NAMES)}
    try:
        names = [s["action"] for s in replay[1:-1]]
        return np.array([ids[n] if isinstance(n, str) else int(n) for n in names], np.uint8)
    except (KeyError, TypeError, ValueError) as err:
        raise DemoFileError(f"{where}: reference_replay has an unknown action ({err})") from None


def write_json_gz(path: Path, obj) -> None:
    """Atomically write an object as gzip-compressed JSON."""
    data = json.dumps(obj, separators=(",", ":")).encode()
    write_bytes_atomic(path, gzip.compress(data, compresslevel=5))


def read_json_gz(path: Path):
    """Read gzip-compressed JSON; DemoFileError names the file when it is missing or corrupt."""
    if not path.is_file():
        raise DemoFileError(f"{path}: no such file")
    try:
        with gzip.open(path, "rt", encoding="utf-8") as fh:
            return json.load(fh)
    except (OSError, EOFError, ValueError) as err:
        raise DemoFileError(f"{path}: not readable gzip JSON ({err})") from None


@dataclass
class Shard:
    """The demos of one house, as written to `content/{scene}.json.gz`."""

    scene: str
    seed: int
    demos: list[Demo]
    goals: dict
    attempted: int


def write_shard(folder: Path, shard: Shard) -> None:
    """Write one house's demos in the Habitat-Web layout (atomically)."""
    episodes = []
    for demo in shard.demos:
        ep = episode_to_json(demo.episode)
        ep["reference_replay"] = reference_replay(demo)
        ep["info"]["success"] = bool(demo.success)
        episodes.append(ep)
    goals = {k: [goal_to_json(g) for g in v] for k, v in shard.goals.items()}
    write_json_gz(folder / "content" / f"{shard.scene}.json.gz",
                  {"episodes": episodes, "goals_by_category": goals,
                   "pirlnav": {"seed": shard.seed, "attempted": shard.attempted}})  # fmt: skip


def read_shard(path: Path) -> Shard:
    """Read one house's demos back; DemoFileError on anything malformed."""
    data = read_json_gz(path)
    try:
        info = data["pirlnav"]
        goals = {k: [goal_from_json(g) for g in v] for k, v in data["goals_by_category"].items()}
        demos = []
        for ep in data["episodes"]:
            replay = ep.pop("reference_replay")
            episode = episode_from_json(ep)
            success = bool(episode.info.pop("success", False))
            actions = actions_from_replay(replay, str(path))
            pos = np.array([s["agent_state"]["position"] for s in replay[:-1]], np.float32)
            yaw = np.array([quaternion_to_yaw(s["agent_state"]["rotation"]) for s in replay[:-1]],
                           np.float32)  # fmt: skip
            if episode.object_category not in GOAL_CATEGORIES:
                raise DemoFileError(f"{path}: unknown category {episode.object_category!r}")
            demos.append(Demo(episode, actions, pos, yaw, success))
        return Shard(path.name.removesuffix(".json.gz"), int(info["seed"]), demos, goals,
                     int(info["attempted"]))  # fmt: skip
    except (KeyError, TypeError, IndexError, ValueError) as err:
        if isinstance(err, DemoFileError):
            raise
        raise DemoFileError(f"{path}: malformed demo episode ({type(err).__name__}: {err})") from None


def write_index(folder: Path, split: str, source: str, shards: list[Shard], extra: dict) -> None:
    """Write index.npz, goals.json.gz, {split}.json.gz and meta.json from complete shards."""
    demos = [d for s in shards for d in s.demos]
    actions = np.concatenate([d.actions for d in demos]) if demos else np.zeros(0, np.uint8)
    lengths = np.array([len(d.actions) for d in demos], np.int64)
    offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    eps = [d.episode for d in demos]
    arrays = {
        "actions": actions.astype(np.uint8),
        "offsets": offsets,
        "positions": np.concatenate([d.positions for d in demos]) if demos else np.zeros((0, 3)),
        "yaws": np.concatenate([d.yaws for d in demos]) if demos else np.zeros(0),
        "success": np.array([d.success for d in demos], bool),
        "episode_id": np.array([e.episode_id for e in eps], dtype=str),
        "scene_id": np.array([e.scene_id for e in eps], dtype=str),
        "start_position": np.array([e.start_position for e in eps]).reshape(-1, 3),
        "start_yaw": np.array([e.start_yaw for e in eps]),
        "object_category": np.array([e.object_category for e in eps], dtype=str),
        "geodesic_distance": np.array([e.geodesic_distance for e in eps]),
    }
    with atomic_path(folder / "index.npz") as tmp, open(tmp, "wb") as fh:
        np.savez(fh, **arrays)
    goals = {k: [goal_to_json(g) for g in v] for s in shards for k, v in s.goals.items()}
    write_json_gz(folder / "goals.json.gz", goals)
    write_json_gz(folder / f"{split}.json.gz", {"episodes": [], **category_maps()})
    attempted = sum(s.attempted for s in shards)
    meta = {
        "source": source,
        "split": split,
        "houses": [s.seed for s in shards],
        "attempted_episodes": attempted,
        "expert_success_rate": len(demos) and sum(d.success for d in demos) / max(attempted, 1),
        **demo_statistics(actions, offsets),
        **extra,
    }
    write_bytes_atomic(folder / "meta.json", json.dumps(meta, indent=1).encode())


def load_demos(folder: str | os.PathLike) -> DemoDataset:
    """Load a demo dataset from its index (fast: the Habitat-Web JSON is not parsed)."""
    folder = Path(folder)
    meta_path, index_path = folder / "meta.json", folder / "index.npz"
    for p in (meta_path, index_path):
        if not p.is_file():
            raise DemoFileError(f"{p}: missing: not a finished demo dataset "
                                "(run `pirlnav demos` again to complete it)")  # fmt: skip
    try:
        meta = json.loads(meta_path.read_text())
    except (OSError, ValueError) as err:
        raise DemoFileError(f"{meta_path}: not readable JSON ({err})") from None
    try:
        with np.load(index_path, allow_pickle=False) as z:
            a = {k: z[k] for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as err:
        raise DemoFileError(f"{index_path}: not a readable index ({err})") from None
    goals_raw = read_json_gz(folder / "goals.json.gz")
    try:
        goals = {k: [goal_from_json(g) for g in v] for k, v in goals_raw.items()}
        eps = [
            Episode(str(a["episode_id"][i]), str(a["scene_id"][i]), a["start_position"][i],
                    float(a["start_yaw"][i]), str(a["object_category"][i]),
                    float(a["geodesic_distance"][i]))  # fmt: skip
            for i in range(len(a["episode_id"]))
        ]
        offsets = a["offsets"]
        if len(offsets) != len(eps) + 1 or offsets[-1] != len(a["actions"]):
            raise ValueError("offsets do not match the actions")
        if len(a["actions"]) and int(a["actions"].max()) >= len(ACTION_NAMES):
            raise ValueError(f"action id {int(a['actions'].max())} is not an action")
    except (KeyError, ValueError, IndexError) as err:
        raise DemoFileError(f"{index_path}: inconsistent index ({err})") from None
    return DemoDataset(EpisodeDataset(eps, goals), a["actions"], offsets, a["positions"],
                       a["yaws"], a["success"], meta)  # fmt: skip
