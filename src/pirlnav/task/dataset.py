"""Episode datasets in Habitat's ObjectNav json.gz layout (REFERENCE.md, Data formats).

A split folder holds `{split}.json.gz` (category maps, no episodes) and one
`content/{scene}.json.gz` per scene with its episodes and `goals_by_category`, keyed
`"<scene basename>_<category>"`; the content file is named after the scene's basename without
extensions (`TEEsavR23oF.basis.glb` -> `TEEsavR23oF.json.gz`). Episodes are read from both
places, as habitat-lab does; goals written inside episodes are regrouped by category, and a
missing `object_category` is taken from the episode's first goal.

Files from elsewhere (HM3D, Habitat-Web) round-trip without loss: every episode and goal keeps
the dict it was read from (`raw`), and the writer gives back each raw value whose field was not
changed since it was read, so extra keys, nulls and string ids come out as they went in.
"""

from __future__ import annotations

import gzip
import json
import os
import shutil
import tempfile
import zlib
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from pirlnav.sim.categories import CATEGORY_ID, GOAL_CATEGORIES
from pirlnav.sim.house import House
from pirlnav.task.episodes import Episode, Goal, quaternion_to_yaw, scene_name, yaw_to_quaternion


class DatasetError(ValueError):
    """An episode file is missing, unreadable or inconsistent; the message names the file."""


@dataclass
class EpisodeDataset:
    """Episodes and the goals they refer to, by `"<scene basename>_<category>"`."""

    episodes: list[Episode] = field(default_factory=list)
    goals_by_category: dict[str, list[Goal]] = field(default_factory=dict)
    header: dict | None = None
    """Top-level keys of the `{split}.json.gz` read (None: the project's category maps)."""
    content_headers: dict[str, dict] = field(default_factory=dict)
    """Per content file name: its top-level keys other than `episodes` (as read)."""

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


def with_scene_format(dataset: EpisodeDataset, scene_format: str) -> EpisodeDataset:
    """The dataset with its embedded houses' scene ids in another form (task.episodes
    SCENE_FORMATS), goals re-keyed to match."""
    from pirlnav.task.episodes import parse_scene, scene_id

    ids = {}
    for scene in dataset.scenes:
        _, _, version = parse_scene(scene)  # ValueError for a scene that is no embedded house
        ids[scene] = scene_id(scene_name(scene), scene_format, version)
    goals = {
        goal_key(ids[ep.scene_id], ep.object_category): dataset.goals_of(ep)
        for ep in dataset.episodes
    }
    eps = [replace(ep, scene_id=ids[ep.scene_id]) for ep in dataset.episodes]
    return EpisodeDataset(eps, goals, header=dataset.header)


def category_maps() -> dict:
    """The project's category maps (task ids and scene annotation ids of the goal categories)."""
    return {
        "category_to_task_category_id": {c: i for i, c in enumerate(GOAL_CATEGORIES)},
        "category_to_scene_annotation_category_id": {c: CATEGORY_ID[c] for c in GOAL_CATEGORIES},
    }


def _round(values, ndigits: int = 4) -> list[float]:
    return [round(float(v), ndigits) for v in values]


def quaternion_json(yaw: float) -> list[float]:
    """A heading as Habitat's [x, y, z, w], rounded to 6 decimals and renormalised (|q| = 1
    to 1e-6; at 4 decimals it was off by up to 7e-5)."""
    q = np.round(yaw_to_quaternion(yaw), 6)
    return [round(float(v), 6) for v in q / np.linalg.norm(q)]


def _same(a, b) -> bool:
    """Equal JSON values (NaN equal to NaN)."""
    if isinstance(a, float) and isinstance(b, float) and a != a and b != b:
        return True
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list | tuple) and isinstance(b, list | tuple):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return type(a) is type(b) and a == b


def merge_raw(raw: dict | None, new: dict, fresh: dict) -> dict:
    """`new` written over the dict it was read from: a field whose value is what reading `raw`
    and writing it again gives (`fresh`) was not changed, so raw's value is kept; raw's extra
    keys are kept in their order; keys `raw` lacks are added only when they changed."""
    if raw is None:
        return new
    out = {
        k: (v if k not in new or _same(new[k], fresh.get(k)) else new[k]) for k, v in raw.items()
    }
    out.update({k: v for k, v in new.items() if k not in raw and not _same(v, fresh.get(k))})
    return out


def goal_to_json(goal: Goal) -> dict:
    """Habitat ObjectGoal dict, view points facing the object (or the dict it was read from)."""
    new = _goal_json(goal)
    return (
        new if goal.raw is None else merge_raw(goal.raw, new, _goal_json(goal_from_json(goal.raw)))
    )


def _goal_json(goal: Goal) -> dict:
    vps = []
    for p, iou in zip(goal.view_points, goal.view_point_iou):
        dx, dz = goal.position[0] - p[0], goal.position[2] - p[2]
        yaw = float(np.arctan2(-dx, -dz))  # facing the object: forward (-sin, -cos) along (dx, dz)
        vps.append(
            {
                "agent_state": {"position": _round(p), "rotation": quaternion_json(yaw)},
                "iou": round(float(iou), 4),
            }
        )
    return {
        "position": _round(goal.position),
        "radius": round(goal.radius, 4),
        "object_id": goal.object_id,
        "object_name": goal.object_name,
        "object_category": goal.object_category,
        "room_id": str(goal.room_id),
        "room_name": goal.room_name,
        "view_points": vps,
    }


def _int_or_str(value) -> int | str:
    """An id as Habitat files hold it: an int where it is one, else the string as it is."""
    try:
        return int(value)
    except (TypeError, ValueError):
        return str(value)


def goal_from_json(d: dict) -> Goal:
    """Inverse of goal_to_json; the dict is kept as `raw` (nulls, extra keys, string ids)."""
    vps = d.get("view_points") or []
    room = _int_or_str(d.get("room_id"))
    return Goal(
        object_id=_int_or_str(d["object_id"]),
        object_name=str(d.get("object_name", "")),
        object_category=str(d["object_category"]),
        position=np.asarray(d["position"], np.float64),
        radius=float(d.get("radius") or 0.0),
        room_id=room if isinstance(room, int) else -1,
        room_name=str(d.get("room_name") or ""),
        view_points=np.asarray([v["agent_state"]["position"] for v in vps], np.float64).reshape(
            -1, 3
        ),
        view_point_iou=np.asarray([v.get("iou", 1.0) for v in vps], np.float64),
        raw=d,
    )


def episode_to_json(ep: Episode) -> dict:
    """Habitat ObjectGoalNavEpisode dict (goals empty: they come from goals_by_category), or
    the dict it was read from with the fields changed since."""
    new = _episode_json(ep)
    return (
        new if ep.raw is None else merge_raw(ep.raw, new, _episode_json(episode_from_json(ep.raw)))
    )


def _episode_json(ep: Episode) -> dict:
    info = {
        "geodesic_distance": round(ep.geodesic_distance, 4),
        "euclidean_distance": round(ep.euclidean_distance, 4),
        **ep.info,
    }
    return {
        "episode_id": ep.episode_id,
        "scene_id": ep.scene_id,
        "start_position": _round(ep.start_position),
        "start_rotation": quaternion_json(ep.start_yaw),
        "info": info,
        "goals": [],
        "start_room": ep.start_room,
        "shortest_paths": None,
        "object_category": ep.object_category,
    }


def episode_from_json(d: dict) -> Episode:
    """Inverse of episode_to_json; the dict is kept as `raw`, so its extra keys (e.g.
    `reference_replay`, `scene_dataset_config`) are written back where they were. A missing
    `object_category` is the first goal's, as in habitat-lab."""
    info = dict(d.get("info") or {})
    category = d.get("object_category")
    if category is None and d.get("goals"):
        category = d["goals"][0]["object_category"]
    return Episode(
        episode_id=str(d["episode_id"]),
        scene_id=str(d["scene_id"]),
        start_position=np.asarray(d["start_position"], np.float64),
        start_yaw=quaternion_to_yaw(d["start_rotation"]),
        object_category=str(category),
        geodesic_distance=float(info.pop("geodesic_distance", np.nan)),
        euclidean_distance=float(info.pop("euclidean_distance", np.nan)),
        start_room=d.get("start_room"),
        info=info,
        raw=d,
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


def file_header(data: dict) -> dict:
    """A file's top-level keys other than `episodes`, to write it back around new episodes."""
    return {k: v for k, v in data.items() if k != "episodes"}


def content_file(episodes: list[dict], goals_json: dict, header: dict | None) -> dict:
    """A content file: episode dicts and goals_by_category JSON over the header it was read
    with (None: the project's). A file read with goals inside its episodes and no
    `goals_by_category` stays so."""
    if header is None:
        return {"episodes": episodes, "goals_by_category": goals_json, **category_maps()}
    out = {"episodes": episodes, **header}
    if "goals_by_category" in header:
        out["goals_by_category"] = goals_json
    return out


def scene_goals(dataset: EpisodeDataset, scene: str) -> dict[str, list[Goal]]:
    """The goals_by_category entries of one scene."""
    base = os.path.basename(scene)
    return {k: v for k, v in dataset.goals_by_category.items() if k.startswith(base + "_")}


def write_dataset(dataset: EpisodeDataset, folder: str | os.PathLike, split: str) -> Path:
    """Write a split folder atomically (built beside it, then renamed into place)."""
    folder = Path(folder)
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=folder.parent, prefix=f".{folder.name}."))
    try:
        header = (
            dataset.header
            if dataset.header is not None
            else {**category_maps(), "goals_by_category": {}}
        )
        _write_json_gz(tmp / f"{split}.json.gz", {"episodes": [], **header})
        for scene in dataset.scenes:
            name = scene_name(scene)
            eps = [episode_to_json(e) for e in dataset.episodes if e.scene_id == scene]
            goals = {
                k: [goal_to_json(g) for g in v] for k, v in scene_goals(dataset, scene).items()
            }
            _write_json_gz(
                tmp / "content" / f"{name}.json.gz",
                content_file(eps, goals, dataset.content_headers.get(name)),
            )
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


def add_file(dataset: EpisodeDataset, data: dict, path: Path) -> list[Episode]:
    """Add one file's episodes and goals (goals inside episodes regrouped, first one wins, as
    habitat-lab's dedup_goals does); DatasetError names the file when it is malformed."""
    try:
        for key, goals in (data.get("goals_by_category") or {}).items():
            dataset.goals_by_category[key] = [goal_from_json(g) for g in goals]
        eps = [episode_from_json(e) for e in data["episodes"]]
        for ep, d in zip(eps, data["episodes"]):
            key = goal_key(ep.scene_id, ep.object_category)
            if d.get("goals") and key not in dataset.goals_by_category:
                dataset.goals_by_category[key] = [goal_from_json(g) for g in d["goals"]]
    except (KeyError, TypeError, ValueError, IndexError) as err:
        raise DatasetError(
            f"{path}: malformed episode or goal ({type(err).__name__}: {err})"
        ) from None
    dataset.episodes.extend(eps)
    return eps


def split_file(path: Path) -> Path:
    """The `{split}.json.gz` of a split folder (beside it a demo folder's goals.json.gz)."""
    if (path / f"{path.name}.json.gz").is_file():
        return path / f"{path.name}.json.gz"
    tops = [p for p in sorted(path.glob("*.json.gz")) if p.name != "goals.json.gz"]
    if len(tops) != 1:
        raise DatasetError(f"{path}: expected one <split>.json.gz, found {len(tops)}")
    return tops[0]


def read_dataset(path: str | os.PathLike, check_categories: bool = True) -> EpisodeDataset:
    """Read `{split}.json.gz` (or its folder) and every `content/*.json.gz` beside it.

    `check_categories=False` takes categories outside the six goal categories (to read and
    re-write another dataset as it is)."""
    path = Path(path)
    if path.is_dir():
        path = split_file(path)
    dataset = EpisodeDataset()
    top = _read_json_gz(path)
    dataset.header = file_header(top)
    add_file(dataset, top, path)
    for content in sorted((path.parent / "content").glob("*.json.gz")):
        data = _read_json_gz(content)
        add_file(dataset, data, content)
        name = content.name.removesuffix(".json.gz")
        dataset.content_headers[name] = file_header(data)
    for ep in dataset.episodes:
        if check_categories and ep.object_category not in GOAL_CATEGORIES:
            raise DatasetError(
                f"{path}: episode {ep.episode_id} has unknown category "
                f"{ep.object_category!r}; known: {', '.join(GOAL_CATEGORIES)}"
            )
        if not dataset.goals_of(ep):
            raise DatasetError(
                f"{path}: episode {ep.episode_id} has no goals for "
                f"{goal_key(ep.scene_id, ep.object_category)}"
            )
    return dataset


def spread_over_houses(dataset: EpisodeDataset, n: int) -> EpisodeDataset:
    """`n` episodes taken from the dataset's houses in turn (a subset that spans all houses,
    for an evaluation shorter than the split), kept in the file's order. In each round every
    house, in the order the file first names them, gives the one of its episodes not yet taken
    whose goal category has the fewest episodes in the subset so far (ties: its earliest), so
    each house gives n / houses episodes and the categories stay as balanced as the houses
    allow: the split's first episodes of each house are not balanced by themselves
    (task.episodes.balance_categories balances the whole split)."""
    houses: dict[str, list[int]] = {}
    for i, ep in enumerate(dataset.episodes):
        houses.setdefault(ep.scene_id, []).append(i)
    cats = [ep.object_category for ep in dataset.episodes]
    n = min(n, len(dataset.episodes))
    taken: list[int] = []
    count: Counter[str] = Counter()
    while len(taken) < n:
        for left in (ids for ids in houses.values() if ids):
            if len(taken) == n:
                break
            pick = min(left, key=lambda i: (count[cats[i]], i))
            left.remove(pick)
            count[cats[pick]] += 1
            taken.append(pick)
    return replace(dataset, episodes=[dataset.episodes[i] for i in sorted(taken)])


def join_datasets(datasets: Iterable[EpisodeDataset]) -> EpisodeDataset:
    """One dataset of the episodes of several, in order (e.g. S and M train episodes for one
    RL run). The first's headers are kept; a scene in two of them must have the same goals."""
    datasets = list(datasets)
    if len(datasets) == 1:
        return datasets[0]
    joined = EpisodeDataset(header=datasets[0].header if datasets else None)
    for d in datasets:
        for key, goals in d.goals_by_category.items():
            have = joined.goals_by_category.setdefault(key, goals)
            if [g.object_id for g in have] != [g.object_id for g in goals]:
                raise DatasetError(f"{key}: the datasets joined have different goals for it")
        joined.episodes.extend(d.episodes)
        for name, header in d.content_headers.items():
            joined.content_headers.setdefault(name, header)
    return joined


def read_datasets(paths: str | os.PathLike | Iterable[str | os.PathLike]) -> EpisodeDataset:
    """`read_dataset` of one path, or of several joined (`join_datasets`)."""
    if isinstance(paths, (str, os.PathLike)):
        return read_dataset(paths)
    return join_datasets(read_dataset(p) for p in paths)


def dataset_from_houses(
    houses: Iterable[House],
    episodes_per_house: int = 20,
    categories: tuple[str, ...] | None = None,
    sampler: str | None = None,
) -> tuple[EpisodeDataset, list[House]]:
    """Episodes sampled in each house (ids numbered across houses, categories balanced over
    them with the `habitat` sampler) and the houses that have any.

    Uses Habitat's body and task defaults (SimConfig, TaskConfig); `categories` limits the
    goal categories; `sampler` (EpisodeConfig.sampler) defaults to that of each house's
    benchmark (`v1` for generator-v1 houses).
    """
    dataset, kept, counts = EpisodeDataset(), [], {}
    for house in houses:
        part = house_part(house, episodes_per_house, categories, sampler=sampler)
        if _add_house(dataset, *_dealt(part, episodes_per_house, counts)):
            kept.append(house)
    return dataset, kept


def dataset_from_house_seeds(
    cache_dir: str | os.PathLike,
    preset: str,
    seeds: Iterable[int],
    episodes_per_house: int = 20,
    categories: tuple[str, ...] | None = None,
    workers: int = 1,
    progress=None,
    goal_floor: str = "any",
    benchmark: str = "v2",
) -> EpisodeDataset:
    """The episodes of benchmark `benchmark` in the cached (else generated and cached) houses
    of `seeds`, in `workers` processes: the same episodes as in one, since each house's
    candidates are drawn from its own seed, and the categories are dealt out (v2) and the ids
    numbered in seed order afterwards. `progress` wraps the per-house iterator (e.g. a tqdm);
    `goal_floor`: EpisodeConfig.goal_floor. A v2 dataset's header names its benchmark."""
    import multiprocessing

    from pirlnav.task.benchmark import get_benchmark

    bench = get_benchmark(benchmark)
    jobs = [
        (str(cache_dir), preset, int(s), episodes_per_house, categories, goal_floor, bench.name)
        for s in seeds
    ]
    wrap = progress or (lambda it: it)
    dataset = EpisodeDataset()
    if bench.sampler != "v1":  # v1's files have the project's plain header, as they always had
        dataset.header = {**category_maps(), "goals_by_category": {}, "benchmark": bench.name}
    counts: dict[str, int] = {}
    if workers <= 1:
        for job in wrap(jobs):
            _add_house(dataset, *_dealt(_seed_part(job), episodes_per_house, counts))
        return dataset
    # spawn, not fork: the caller may hold torch / numba thread pools a fork would copy broken
    with multiprocessing.get_context("spawn").Pool(workers) as pool:
        for part in wrap(pool.imap(_seed_part, jobs, chunksize=4)):
            _add_house(dataset, *_dealt(part, episodes_per_house, counts))
    return dataset


def house_part(
    house: House,
    episodes_per_house: int,
    categories: tuple[str, ...] | None,
    goal_floor: str = "any",
    sampler: str | None = None,
) -> tuple:
    """(episodes numbered from 0 or, with the `habitat` sampler, candidates by category to
    deal out, goals by category) of one house; `sampler` defaults to its benchmark's."""
    from pirlnav.config import SimConfig, TaskConfig
    from pirlnav.sim.navmesh import build_navgrid
    from pirlnav.task.benchmark import BENCHMARKS, benchmark_of_generator
    from pirlnav.task.episodes import house_candidates, house_episodes

    sim, task = SimConfig(), TaskConfig()
    bench = BENCHMARKS[benchmark_of_generator(house.version)]
    cfg = replace(
        bench.episode_config(episodes_per_house, goal_floor), sampler=sampler or bench.sampler
    )
    nav = build_navgrid(house, sim.agent_radius, sim.agent_height, sim.max_climb)
    if cfg.sampler == "habitat":
        return house_candidates(house, nav, sim, task, cfg, categories)
    return house_episodes(house, nav, sim, task, cfg, 0, categories=categories)


def _dealt(part: tuple, per_house: int, counts: dict) -> tuple[list[Episode], dict]:
    """A house part as (episodes, goals): candidates by category dealt out against the split's
    running category counts (task.episodes.balance_categories); episodes as they are."""
    from pirlnav.task.episodes import balance_categories

    found, goals = part
    if isinstance(found, dict):
        found = balance_categories([found], per_house, counts)[0]
    return found, goals


def _seed_part(job: tuple) -> tuple:
    """house_part of the house of (cache, preset, seed, per_house, categories, goal_floor,
    benchmark): a pool's job."""
    from pirlnav.sim.generate import load_or_generate
    from pirlnav.task.benchmark import get_benchmark

    cache, preset, seed, per_house, categories, goal_floor, benchmark = job
    house = load_or_generate(cache, preset, seed, version=get_benchmark(benchmark).generator)
    return house_part(house, per_house, categories, goal_floor)


def _add_house(dataset: EpisodeDataset, eps: list[Episode], goals: dict) -> bool:
    """Append one house's episodes (renumbered after the dataset's) and goals; False when it
    has none."""
    if not eps:
        return False
    first = len(dataset.episodes)
    dataset.episodes += [replace(e, episode_id=str(first + i)) for i, e in enumerate(eps)]
    for cat, cat_goals in goals.items():
        dataset.goals_by_category[goal_key(eps[0].scene_id, cat)] = cat_goals
    return True
