"""Demonstration datasets: Habitat-Web episodes with `reference_replay`, plus a fast index.

A dataset folder (`data/demos/{source}/{split}/`) holds
- `{split}.json.gz` and `content/{scene}.json.gz`: Habitat's ObjectNav layout, each episode
  carrying `reference_replay` as Habitat-Web writes it (its parse_objectnav_dataset.py): a
  first entry copying the first action's entry with action STOP, then one entry per action with
  the pose after it. Habitat-Web's recorded actions have no STOP, so it appends a copy of the
  last entry as the agent's STOP; ours end with the agent's own STOP, which is that entry. So a
  demo of T actions has T + 1 entries, and PIRLNav's loader (which drops `len > 500`) keeps
  demos of up to 499 actions. Files written before this layout (T + 2 entries, a copy of the
  final STOP at the end) are still read: their `pirlnav` block has no `reference_replay` key.
  Habitat-Web files from elsewhere (no `pirlnav` block; HM3D's have `agent_state: null`) are
  read too, their poses NaN where the file has none;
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
from pirlnav.sim.agent import ACTION_NAMES, MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT
from pirlnav.sim.categories import GOAL_CATEGORIES
from pirlnav.task.dataset import (
    DatasetError,
    EpisodeDataset,
    add_file,
    category_maps,
    content_file,
    episode_to_json,
    file_header,
    goal_from_json,
    goal_to_json,
    join_datasets,
    quaternion_json,
)
from pirlnav.task.episodes import Episode, parse_scene_id, quaternion_to_yaw

SOURCES = ("sp", "fe", "hd")
"""Demonstration sources: shortest paths, frontier exploration, human (`pirlnav teleop`)."""
MAX_DEMO_STEPS = 500  # REFERENCE.md: PIRLNav drops demos longer than 500 steps
FORK_MAX_REPLAY = 500
"""PIRLNav's ObjectNav-v2 loader drops an episode whose `reference_replay` is longer."""
REPLAY_LAYOUT = "habitat-web"
"""The `pirlnav` block's `reference_replay` value for the T + 1 layout (see the docstring)."""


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

    def subset(self, keep: list[int]) -> DemoDataset:
        """The demos `keep` (indices, in that order) as a dataset of their own."""
        if not keep:
            raise ValueError("an empty subset of demos")
        acts = [self.actions_of(i) for i in keep]
        poses = [self.poses_of(i) for i in keep]
        offsets = np.concatenate([[0], np.cumsum([len(a) for a in acts])])
        episodes = EpisodeDataset(
            [self.episodes.episodes[i] for i in keep], self.episodes.goals_by_category
        )
        return DemoDataset(
            episodes,
            np.concatenate(acts),
            offsets.astype(self.offsets.dtype),
            np.concatenate([p for p, _ in poses]),
            np.concatenate([y for _, y in poses]),
            self.success[np.asarray(keep)],
            dict(self.meta),
        )


def inflection_weights(actions: np.ndarray, coef: float) -> np.ndarray:
    """Per-step BC weights: `coef` where the action differs from the previous one, else 1.

    The first step of a demo counts as an inflection (there is no previous action). Unlike
    the public PIRLNav code, the flag sits on the step whose label changed, not one later.
    """
    actions = np.asarray(actions)
    change = np.ones(len(actions), bool)
    change[1:] = actions[1:] != actions[:-1]
    return np.where(change, coef, 1.0)


def turn_patterns(actions: np.ndarray, offsets: np.ndarray) -> dict:
    """Shares of steps that start a zig-zag (F, turn, F, the opposite turn) or a reversal (a
    turn straight after the opposite turn), within demos: what a smoother expert removes."""
    a = np.asarray(actions, np.int64)
    starts = np.zeros(len(a), np.int64)
    np.add.at(starts, offsets[1:-1][offsets[1:-1] < len(a)], 1)
    demo = np.cumsum(starts)  # the demo of every step

    def window(k: int) -> list[np.ndarray]:
        """The actions at t, ..., t+k-1 for every t whose k steps lie in one demo."""
        t = np.arange(max(len(a) - k + 1, 0))
        t = t[demo[t] == demo[t + k - 1]]
        return [a[t + i] for i in range(k)]

    def turn(x: np.ndarray) -> np.ndarray:
        return (x == TURN_LEFT) | (x == TURN_RIGHT)

    x0, x1, x2, x3 = window(4)
    zig = (x0 == MOVE_FORWARD) & (x2 == MOVE_FORWARD) & turn(x1) & turn(x3) & (x1 != x3)
    y0, y1 = window(2)
    rev = turn(y0) & turn(y1) & (y0 != y1)
    n = max(len(a), 1)
    return {"zigzag_share": float(zig.sum() / n), "reversal_share": float(rev.sum() / n)}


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
        "demos": len(lengths),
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
                "rotation": quaternion_json(float(demo.yaws[t])),
                "sensor_data": {},
            },
        }

    steps = [step(int(a), t + 1) for t, a in enumerate(demo.actions)]
    first = dict(steps[0] if steps else step(STOP, 0), action=ACTION_NAMES[STOP])
    return [first] + steps


def actions_from_replay(replay: list[dict], where: str, trailing_copy: bool = False) -> np.ndarray:
    """Action ids of a `reference_replay`: every entry after the first (and before the last,
    for the project's files written with a trailing copy of the final STOP)."""
    ids = {name: i for i, name in enumerate(ACTION_NAMES)}
    try:
        names = [s["action"] for s in replay[1 : len(replay) - trailing_copy]]
        return np.array([ids[n] if isinstance(n, str) else int(n) for n in names], np.uint8)
    except (KeyError, TypeError, ValueError) as err:
        raise DemoFileError(f"{where}: reference_replay has an unknown action ({err})") from None


def replay_poses(replay: list[dict], episode: Episode, trailing_copy: bool) -> tuple:
    """(positions (T + 1, 3), yaws (T + 1,)): the start, then each entry's pose; NaN where an
    entry has no agent_state (HM3D's Habitat-Web files)."""
    steps = replay[: len(replay) - 1] if trailing_copy else [None, *replay[1:]]
    pos = np.full((len(steps), 3), np.nan, np.float32)
    yaw = np.full(len(steps), np.nan, np.float32)
    pos[0], yaw[0] = episode.start_position, episode.start_yaw
    for t, s in enumerate(steps[1:], 1):
        state = s.get("agent_state") if isinstance(s, dict) else None
        if state and state.get("position") is not None:
            pos[t] = state["position"]
        if state and state.get("rotation") is not None:
            yaw[t] = quaternion_to_yaw(state["rotation"])
    return pos, yaw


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
    header: dict | None = None
    """Top-level keys of the file it was read from, other than `episodes` (None: ours)."""
    _goals_json: dict | None = field(default=None, init=False, repr=False, compare=False)

    def goals_json(self) -> dict:
        """goals_by_category as Habitat JSON, made once: the index rewrites it every batch."""
        if self._goals_json is None:
            self._goals_json = {k: [goal_to_json(g) for g in v] for k, v in self.goals.items()}
        return self._goals_json


def demo_to_json(demo: Demo, ours: bool = True) -> dict:
    """A demo's episode dict with its `reference_replay` (the one read, if its actions are).
    `info.success` is written unless reading would give it back without: a file without our
    `pirlnav` block (`ours` false: Habitat-Web's) counts a demo without the field as a success
    (read_shard), so such a file's successful demos stay as they were."""
    ep = episode_to_json(demo.episode)
    raw = demo.episode.raw or {}
    replay = raw.get("reference_replay")
    if replay is None or not np.array_equal(actions_from_replay(replay, ""), demo.actions):
        ep["reference_replay"] = reference_replay(demo)
    implied = raw and "success" not in (raw.get("info") or {}) and not ours and demo.success
    if not implied:
        ep["info"] = {**ep["info"], "success": bool(demo.success)}
    return ep


def write_shard(folder: Path, shard: Shard) -> None:
    """Write one house's demos in the Habitat-Web layout (atomically)."""
    header = dict(shard.header) if shard.header is not None else {"goals_by_category": {}}
    if shard.header is None or "pirlnav" in header:
        header["pirlnav"] = {
            "seed": shard.seed,
            "attempted": shard.attempted,
            "reference_replay": REPLAY_LAYOUT,
        }
    ours = "pirlnav" in header
    obj = content_file([demo_to_json(d, ours) for d in shard.demos], shard.goals_json(), header)
    write_json_gz(folder / "content" / f"{shard.scene}.json.gz", obj)


def read_shard(path: Path) -> Shard:
    """Read one house's demos back (or a Habitat-Web file's); DemoFileError on anything
    malformed. A file without our `pirlnav` block gets its seed from the scene id where that
    names an embedded house (else -1) and counts every demo as attempted."""
    data = read_json_gz(path)
    try:
        info = data.get("pirlnav")
        old = info is not None and "reference_replay" not in info
        scratch = EpisodeDataset()
        add_file(scratch, data, path)
        demos = []
        for episode, ep in zip(scratch.episodes, data["episodes"]):
            replay = ep["reference_replay"]
            if old:  # written again in the Habitat-Web layout
                episode.raw = {k: v for k, v in ep.items() if k != "reference_replay"}
            success = bool(episode.info.pop("success", info is None))
            actions = actions_from_replay(replay, str(path), old)
            pos, yaw = replay_poses(replay, episode, old)
            if episode.object_category not in GOAL_CATEGORIES:
                raise DemoFileError(f"{path}: unknown category {episode.object_category!r}")
            demos.append(Demo(episode, actions, pos, yaw, success))
        header = file_header(data)
        scene = path.name.removesuffix(".json.gz")
        if info is not None:
            return Shard(
                scene,
                int(info["seed"]),
                demos,
                scratch.goals_by_category,
                int(info["attempted"]),
                header,
            )
        seed = _seed_of(demos[0].episode.scene_id) if demos else -1
        return Shard(scene, seed, demos, scratch.goals_by_category, len(demos), header)
    except (KeyError, TypeError, IndexError, ValueError) as err:
        if isinstance(err, DemoFileError):
            raise
        if isinstance(err, DatasetError):  # already names the file
            raise DemoFileError(str(err)) from None
        raise DemoFileError(
            f"{path}: malformed demo episode ({type(err).__name__}: {err})"
        ) from None


def _seed_of(scene: str) -> int:
    try:
        return parse_scene_id(scene)[1]
    except ValueError:
        return -1


def index_arrays(demos: list[Demo]) -> dict[str, np.ndarray]:
    """The flat arrays of index.npz (see DemoDataset) of a list of demos."""
    actions = np.concatenate([d.actions for d in demos]) if demos else np.zeros(0, np.uint8)
    lengths = np.array([len(d.actions) for d in demos], np.int64)
    offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    eps = [d.episode for d in demos]
    return {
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


def write_index(folder: Path, split: str, source: str, shards: list[Shard], extra: dict) -> None:
    """Write index.npz, goals.json.gz, {split}.json.gz and meta.json from complete shards."""
    demos = [d for s in shards for d in s.demos]
    arrays = index_arrays(demos)
    actions, offsets = arrays["actions"], arrays["offsets"]
    with atomic_path(folder / "index.npz") as tmp, open(tmp, "wb") as fh:
        np.savez(fh, **arrays)
    goals = {k: v for s in shards for k, v in s.goals_json().items()}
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
            raise DemoFileError(
                f"{p}: missing: not a finished demo dataset "
                "(run `pirlnav demos` again to complete it)"
            )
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
            Episode(
                str(a["episode_id"][i]),
                str(a["scene_id"][i]),
                a["start_position"][i],
                float(a["start_yaw"][i]),
                str(a["object_category"][i]),
                float(a["geodesic_distance"][i]),
            )
            for i in range(len(a["episode_id"]))
        ]
        offsets = a["offsets"]
        if len(offsets) != len(eps) + 1 or offsets[-1] != len(a["actions"]):
            raise ValueError("offsets do not match the actions")
        if len(a["actions"]) and int(a["actions"].max()) >= len(ACTION_NAMES):
            raise ValueError(f"action id {int(a['actions'].max())} is not an action")
    except (KeyError, ValueError, IndexError) as err:
        raise DemoFileError(f"{index_path}: inconsistent index ({err})") from None
    return DemoDataset(
        EpisodeDataset(eps, goals),
        a["actions"],
        offsets,
        a["positions"],
        a["yaws"],
        a["success"],
        meta,
    )


def join_demos(datasets: list[DemoDataset], names: list[str] | None = None) -> DemoDataset:
    """One dataset of the demos of several, in order (e.g. S and M demos for one BC run). Its
    meta has the joined statistics, the sources, and `parts` (each dataset's own meta)."""
    if len(datasets) == 1:
        return datasets[0]
    if not datasets:
        raise DemoFileError("no demo dataset to join")
    starts = np.cumsum([0] + [len(d.actions) for d in datasets])[:-1]  # of each in the join
    offsets = np.concatenate(
        [datasets[0].offsets[:1]]
        + [d.offsets[1:] + s for d, s in zip(datasets, starts, strict=True)]
    )
    actions = np.concatenate([d.actions for d in datasets])
    parts = [
        dict(d.meta, folder=n)
        for d, n in zip(datasets, names or [None] * len(datasets), strict=True)
    ]
    meta = {
        "source": "+".join(dict.fromkeys(str(d.meta.get("source", "demos")) for d in datasets)),
        "parts": parts,
        **demo_statistics(actions, offsets),
    }
    return DemoDataset(
        join_datasets([d.episodes for d in datasets]),
        actions,
        offsets,
        np.concatenate([d.positions for d in datasets]),
        np.concatenate([d.yaws for d in datasets]),
        np.concatenate([d.success for d in datasets]),
        meta,
    )


def load_demo_folders(folders: str | os.PathLike | list) -> DemoDataset:
    """`load_demos` of one folder, or of several joined (`join_demos`)."""
    if isinstance(folders, (str, os.PathLike)):
        return load_demos(folders)
    return join_demos([load_demos(f) for f in folders], [os.fspath(f) for f in folders])


def write_first_demos(src: Path, dst: Path, n: int) -> Path:
    """A demo dataset of the first `n` demos of `src` (in its index order), written with the
    ordinary shard / index writers, so BC on it sees exactly those demos."""
    meta = json.loads((src / "meta.json").read_text())
    if meta["demos"] < n:
        raise ValueError(f"{src}: {meta['demos']} demos, fewer than the {n} asked for")
    left = [n]

    def first(shard: Shard) -> Shard:
        take = shard.demos[: left[0]]
        left[0] -= len(take)
        return Shard(shard.scene, shard.seed, take, shard.goals, shard.attempted)

    write_demo_selection(src, dst, first, {"first_of": str(src), "first": n})
    return dst


def write_demo_selection(src: Path, dst: Path, choose, extra: dict) -> int:
    """Write into `dst` (replacing it) the shards `choose(shard)` gives for each house of the
    demo dataset `src`, in index order (a shard without demos is left out), with the ordinary
    shard / index writers; `extra` joins meta.json. Returns the number of demos written."""
    import shutil

    meta = json.loads((src / "meta.json").read_text())
    shards = {s.seed: s for s in map(read_shard, shard_paths(src))}
    if dst.exists():
        shutil.rmtree(dst)  # an earlier, interrupted selection: start again
    kept = []
    for seed in meta["houses"]:
        shard = choose(shards[seed])
        if shard.demos:
            write_shard(dst, shard)
            kept.append(shard)
    if not kept:
        raise ValueError(f"{src}: no demo was selected")
    keep = {
        k: meta[k]
        for k in ("preset", "resolution", "keep_failed", "episodes_per_house")
        if k in meta
    }
    write_index(dst, meta["split"], meta["source"], kept, keep | extra)
    return sum(len(s.demos) for s in kept)


def write_storey_changing_demos(src: Path, dst: Path, houses_dir: Path) -> int:
    """The demos of `src` that end on another storey than they start (the climbs and descents
    of M houses), as a dataset of their own in `dst`, e.g. for `finetune --recipe dapg --demos
    DST`: a BC loss on the stairs during RL. Each house's `attempted` becomes the number kept.
    Returns that number."""
    from pirlnav.sim.generate import load_or_generate
    from pirlnav.task.episodes import parse_scene

    def changing(shard: Shard) -> Shard:
        if not shard.demos:
            return shard
        preset, seed, version = parse_scene(shard.demos[0].episode.scene_id)
        house = load_or_generate(houses_dir, preset, seed, version=version)
        take = [
            d
            for d in shard.demos
            if house.storey_at(d.positions[0, 1]) != house.storey_at(d.positions[-1, 1])
        ]
        return Shard(shard.scene, shard.seed, take, shard.goals, len(take))

    return write_demo_selection(src, dst, changing, {"storey_changing_of": str(src)})


def shard_paths(folder: Path) -> list[Path]:
    """The content files of a demo folder, in index order."""
    return sorted((Path(folder) / "content").glob("*.json.gz"))


def read_habitat_demos(path: str | os.PathLike) -> DemoDataset:
    """Demos straight from Habitat-Web files: one content file, or a folder with `content/`
    (PIRLNav's, Habitat-Web's or ours), without index.npz or meta.json. The scenes need not
    exist here: actions and episode fields are all that is read (poses NaN where absent)."""
    path = Path(path)
    paths = shard_paths(path) if path.is_dir() else [path]
    if not paths:
        raise DemoFileError(f"{path}: no content/*.json.gz demo files")
    shards = [read_shard(p) for p in paths]
    demos = [d for s in shards for d in s.demos]
    empty = [d.episode for d in demos if len(d.actions) == 0]
    if empty:
        raise DemoFileError(
            f"{path}: demo {empty[0].episode_id} ({empty[0].scene_id}) has no actions"
        )
    a = index_arrays(demos)
    goals = {k: v for s in shards for k, v in s.goals.items()}
    meta = {
        "source": "habitat-web",
        "files": len(paths),
        "attempted_episodes": sum(s.attempted for s in shards),
        **demo_statistics(a["actions"], a["offsets"]),
    }
    return DemoDataset(
        EpisodeDataset([d.episode for d in demos], goals),
        a["actions"],
        a["offsets"],
        a["positions"],
        a["yaws"],
        a["success"],
        meta,
    )


def check_demos(folder: str | os.PathLike) -> int:
    """Check that a demo folder's Habitat-Web copy (content/*.json.gz) and its index.npz hold
    the same demos: keys (scene_id, episode_id), actions, poses and success. Returns the
    number of demos; DemoFileError names the first difference (or the unreadable file)."""
    folder = Path(folder)
    index = load_demos(folder)
    where = {(e.scene_id, e.episode_id): i for i, e in enumerate(index.episodes.episodes)}
    seen = 0
    for path in shard_paths(folder):
        for d in read_shard(path).demos:
            key = (d.episode.scene_id, d.episode.episode_id)
            if key not in where:
                raise DemoFileError(f"{path}: demo {key} is not in index.npz")
            i = where[key]
            pos, yaw = index.poses_of(i)
            diff = _first_difference(d, index.actions_of(i), pos, yaw, bool(index.success[i]))
            if diff:
                raise DemoFileError(f"{path}: demo {key}: {diff} differ from index.npz")
            seen += 1
    if seen != len(index):
        raise DemoFileError(f"{folder / 'content'}: {seen} demos, index.npz has {len(index)}")
    return seen


def _first_difference(d: Demo, actions, pos, yaw, success: bool) -> str | None:
    if len(d.actions) != len(actions):
        return f"lengths ({len(d.actions)} actions in content, {len(actions)} in the index)"
    if not np.array_equal(d.actions, actions):
        return f"actions (first at step {int(np.flatnonzero(d.actions != actions)[0])})"
    if not np.allclose(d.positions, pos, atol=2e-4, equal_nan=True):
        return "positions"
    turn = np.angle(np.exp(1j * (d.yaws.astype(np.float64) - yaw)))
    if np.nanmax(np.abs(turn), initial=0.0) > 1e-4:
        return "headings"
    if d.success != success:
        return "success flags"
    return None
