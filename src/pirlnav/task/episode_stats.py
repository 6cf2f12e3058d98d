"""What an episode split holds: `pirlnav episodes stats DIR` (docs/benchmark.md).

Counts by goal category and by storey change, the distributions of the start's geodesic
distance to the nearest view point and of its ratio to the straight-line distance, and how
often a goal is in view in the first frame. Storeys and first frames need the houses, so they
are measured for embedded houses only (None for other scenes, e.g. HM3D's).
"""

from __future__ import annotations

from collections import Counter

import numpy as np

from pirlnav.sim.categories import GOAL_CATEGORIES
from pirlnav.sim.house import House
from pirlnav.task.dataset import EpisodeDataset

VISIBLE_SHARE = 0.01
"""A goal is in view when its category covers at least this share of the first 64x64 frame
(the failure report's "in view", evaluate.failures.FailureConfig.min_view_share)."""
RESOLUTION = 64
"""First frames are rendered at this size (the policies' own)."""


def quantiles(values: np.ndarray) -> dict[str, float] | None:
    """{min, median, p90, max, mean} of the finite values; None when there are none."""
    v = np.asarray(values, np.float64)
    v = v[np.isfinite(v)]
    if len(v) == 0:
        return None
    return {
        "min": float(v.min()),
        "median": float(np.median(v)),
        "p90": float(np.percentile(v, 90)),
        "max": float(v.max()),
        "mean": float(v.mean()),
    }


def storey_changes(dataset: EpisodeDataset, houses: list[House]) -> np.ndarray:
    """Per episode, whether the geodesically nearest view point of its goals lies on another
    storey than its start (the evaluator's rule, task.episodes.nearest_goal_floor)."""
    from pirlnav.sim.agent import build_nav_bank
    from pirlnav.sim.navmesh import build_navgrid
    from pirlnav.task.episodes import nearest_goal_floor, scene_name

    by_name = {h.name: h for h in houses}
    out = np.zeros(len(dataset.episodes), bool)
    by_scene: dict[str, list[int]] = {}
    for i, ep in enumerate(dataset.episodes):
        by_scene.setdefault(ep.scene_id, []).append(i)
    for scene, idx in by_scene.items():
        house = by_name[scene_name(scene)]
        if house.num_storeys < 2:
            continue
        nav = build_navgrid(house)
        bank = build_nav_bank([nav])
        for cat in {dataset.episodes[i].object_category for i in idx}:
            rows = [i for i in idx if dataset.episodes[i].object_category == cat]
            start = np.array([dataset.episodes[i].start_position for i in rows])
            goals = dataset.goals_of(dataset.episodes[rows[0]])
            floor = nearest_goal_floor(bank, nav, house, start, goals)
            out[rows] = (floor >= 0) & (floor != house.storeys_at(start[:, 1]))
    return out


def goal_in_first_frame(
    dataset: EpisodeDataset, houses: list[House], batch: int = 256
) -> np.ndarray:
    """Per episode, whether its goal category covers >= VISIBLE_SHARE of the first frame
    (rendered at the start pose, camera level)."""
    from pirlnav.config import SimConfig
    from pirlnav.sim.categories import goal_category_id
    from pirlnav.sim.render import Renderer
    from pirlnav.sim.world import build_world_bank
    from pirlnav.task.episodes import scene_name

    sim = SimConfig(height=RESOLUTION, width=RESOLUTION)
    names = [scene_name(s) for s in dataset.scenes]
    by_name = {h.name: h for h in houses}
    bank_houses = [by_name[n] for n in names]
    index = {n: k for k, n in enumerate(names)}
    renderer = Renderer(build_world_bank(bank_houses), sim.height, sim.width, sim.hfov)
    eps = dataset.episodes
    out = np.zeros(len(eps), bool)
    for lo in range(0, len(eps), batch):
        chunk = eps[lo : lo + batch]
        k = np.array([index[scene_name(e.scene_id)] for e in chunk], np.int64)
        cam = np.array([e.start_position for e in chunk], np.float64) + [
            0.0,
            sim.camera_height,
            0.0,
        ]
        yaw = np.array([e.start_yaw for e in chunk], np.float64)
        inst = renderer.render(k, cam, yaw, np.zeros(len(chunk)))["instance"]
        for j, e in enumerate(chunk):
            cats = bank_houses[k[j]].instance_category[inst[j]]
            share = float(np.mean(cats == goal_category_id(e.object_category)))
            out[lo + j] = share >= VISIBLE_SHARE
    return out


def episode_stats(dataset: EpisodeDataset, houses: list[House] | None) -> dict:
    """The statistics of a split (module docstring); `houses` None: no storeys or frames."""
    from pirlnav.task.benchmark import dataset_benchmark

    eps = dataset.episodes
    geo = np.array([e.geodesic_distance for e in eps], np.float64)
    euc = np.array([e.euclidean_distance for e in eps], np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = geo / euc
    cats = Counter(e.object_category for e in eps)
    out = {
        "episodes": len(eps),
        "houses": len(dataset.scenes),
        "benchmark": dataset_benchmark(dataset),
        "categories": {c: cats.get(c, 0) for c in GOAL_CATEGORIES},
        "geodesic_distance": quantiles(geo),
        "geodesic_euclidean_ratio": quantiles(ratio),
        "share_ratio_below_1_1": float(np.mean(ratio[np.isfinite(ratio)] < 1.1))
        if np.isfinite(ratio).any()
        else None,
        "cross_storey": None,
        "cross_storey_episodes": None,
        "cross_storey_by_category": None,
        "goal_visible_at_start": None,
    }
    if houses is not None and eps:
        cross = storey_changes(dataset, houses)
        names = np.array([e.object_category for e in eps])
        out["cross_storey"] = float(cross.mean())
        out["cross_storey_episodes"] = int(cross.sum())
        out["cross_storey_by_category"] = {c: int(cross[names == c].sum()) for c in GOAL_CATEGORIES}
        out["goal_visible_at_start"] = float(goal_in_first_frame(dataset, houses).mean())
    return out


def stats_markdown(columns: dict[str, dict], reference: dict[str, dict] | None = None) -> str:
    """A table of several splits' statistics side by side (column name -> episode_stats), and
    of published reference numbers (e.g. HM3D's, with their source in the column name)."""
    cols = {**columns, **(reference or {})}

    def cell(s: dict, key: str, sub: str | None = None, pct: bool = False) -> str:
        v = s.get(key)
        if isinstance(v, dict) and sub is not None:
            v = v.get(sub)
        if v is None:
            return "—"
        if isinstance(v, str):
            return v
        return f"{100 * v:.1f}%" if pct else (f"{v:,}" if isinstance(v, int) else f"{v:.2f}")

    rows = [
        ("episodes", "episodes", None, False),
        ("houses", "houses", None, False),
        ("benchmark", "benchmark", None, False),
    ]
    rows += [(f"{c} episodes", "categories", c, False) for c in GOAL_CATEGORIES]
    rows += [
        (f"geodesic distance {q} (m)", "geodesic_distance", q, False)
        for q in ("min", "median", "mean", "p90", "max")
    ]
    rows += [
        (f"geodesic / Euclidean {q}", "geodesic_euclidean_ratio", q, False)
        for q in ("min", "median", "p90", "max")
    ]
    rows += [
        ("ratio below 1.1", "share_ratio_below_1_1", None, True),
        ("goal on another storey", "cross_storey", None, True),
        ("goal in view in the first frame", "goal_visible_at_start", None, True),
    ]
    lines = ["| | " + " | ".join(cols) + " |", "| --- |" + " ---: |" * len(cols)]
    for label, key, sub, pct in rows:
        lines.append(
            f"| {label} | " + " | ".join(cell(s, key, sub, pct) for s in cols.values()) + " |"
        )
    return "\n".join(lines) + "\n"
