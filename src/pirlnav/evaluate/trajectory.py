"""Per-step trajectories of an evaluation, recorded from what the env already computes.

For every episode and step: position, heading, pitch, action, collision, geodesic distance to
the nearest goal view point, floor, and the object instances in view with their pixel counts
and mean depth (from the instance and depth images the env renders anyway). Each step costs
one compiled pass over the batch's pixels into an (env, instance) table (numba; a NumPy
bincount over (env, instance) keys measured about twice as slow); no Python loop over pixels
or envs.

On disk, `trajectories.npz` beside results.json holds flat arrays with offsets (a CSR layout):
episode i's rows are `step_offset[i]:step_offset[i + 1]`, `num_steps + 1` of them (row t is the
pose the agent acted from at step t; the last row is the final pose, action -1); row r's
instances in view are `view_offset[r]:view_offset[r + 1]`. Per-episode context (annotated goal
instances, the nearest goal's floor, reachable area, objects near the final pose) makes the
file enough for failure analysis without the houses. Load it with `load_trajectories`.
"""

from __future__ import annotations

import os
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numba as nb
import numpy as np

from pirlnav.atomic import atomic_path
from pirlnav.sim.agent import LOOK_DOWN, LOOK_UP, MAX_PITCH
from pirlnav.sim.categories import CATEGORIES, GOAL_CATEGORIES, STRUCTURE_CATEGORIES
from pirlnav.sim.house import House
from pirlnav.sim.navmesh import NavGrid

FORMAT_VERSION = 1
FILE_NAME = "trajectories.npz"
CELL_SIZE = 0.5
"""Edge (m) of the floor cells counted as visited / reachable (looping, coverage)."""
NEAR_END_RADIUS = 1.5
"""Objects whose footprint is within this distance (m) of the final pose are recorded."""
NUM_OBJECT_CATEGORIES = len(CATEGORIES) - len(STRUCTURE_CATEGORIES)


class TrajectoryFileError(ValueError):
    """A trajectories.npz is missing, unreadable or of another format version."""


def floors_of(floor_heights: np.ndarray, house: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Storey index of heights y (N,) in houses (N,), from a (K, F) table padded with +inf
    (House.storey_at, vectorised)."""
    below = floor_heights[house] <= (np.asarray(y)[:, None] + 0.05)
    return np.maximum(below.sum(axis=1) - 1, 0)


def floor_table(houses: list[House]) -> np.ndarray:
    """(K, F) walking-plane heights of every storey of each house, +inf past the last."""
    f = max(h.num_storeys for h in houses)
    out = np.full((len(houses), f), np.inf)
    for k, h in enumerate(houses):
        out[k, : h.num_storeys] = [h.floor_height(s) for s in range(h.num_storeys)]
    return out


def cells_of(position: np.ndarray, floor: np.ndarray, cell: float = CELL_SIZE) -> np.ndarray:
    """Integer (n, 3) keys (floor, cell x, cell z) of positions on their floors."""
    p = np.asarray(position)
    return np.stack(
        [np.asarray(floor), np.floor(p[:, 0] / cell), np.floor(p[:, 2] / cell)], axis=1
    ).astype(np.int64)


def reachable_cells(house: House, nav: NavGrid, cell: float = CELL_SIZE) -> int:
    """Number of floor cells holding a navigable node (the reachable area, in cells)."""
    pos = nav.node_positions(np.flatnonzero(nav.navigable.ravel()))
    floors = floors_of(floor_table([house]), np.zeros(len(pos), np.int64), pos[:, 1])
    return int(len(np.unique(cells_of(pos, floors, cell), axis=0)))


@nb.njit(cache=True)
def _instance_histogram(semantic, depth, lo, scale, count, depth_sum):
    """Pixel count and depth sum (lo + scale * value, metres) of every (env, instance) pair
    of a batch of instance images (N, P) into (N, I) tables: one pass over the pixels."""
    for e in range(semantic.shape[0]):
        for p in range(semantic.shape[1]):
            i = semantic[e, p]
            count[e, i] += 1
            depth_sum[e, i] += lo + scale * depth[e, p]


class TrajectoryRecorder:
    """Collects the rows of a batched evaluation; call `before` and `after` around each step."""

    def __init__(self, env):
        self.env = env
        sim = env.config.sim
        self.depth_range = (sim.depth_min, sim.depth_max) if sim.normalize_depth else None
        self.image_pixels = sim.height * sim.width
        inst = max(len(t) for t in env.instance_category)
        self.num_instances = inst
        table = np.full((len(env.houses), inst), -1, np.int64)
        for k, t in enumerate(env.instance_category):
            table[k, : len(t)] = t
        self.category_table = table
        self.floor_heights = floor_table(env.houses)
        self.rows: list[dict[str, np.ndarray]] = []
        self.views: list[np.ndarray] = []
        self._count = 0

    def before(self, obs: dict) -> dict[str, np.ndarray]:
        """The pose and view every env acts from (copied: the env moves them in place)."""
        env = self.env
        return {
            "episode": env.episode_index.copy(),
            "step": env.steps.copy(),
            "position": env.position.astype(np.float32),
            "yaw": env.yaw.astype(np.float32),
            "pitch": env.pitch.astype(np.float32),
            "distance": env.distance.astype(np.float32),
            "floor": floors_of(self.floor_heights, env.house, env.position[:, 1]),
            "semantic": obs["semantic"],
            "depth": obs["depth"],
        }

    def _view_entries(
        self, semantic: np.ndarray, depth: np.ndarray, keep: np.ndarray, first_row: int
    ) -> np.ndarray:
        """(n, 5) rows [row id, instance, category, pixels, mean depth m] of kept envs."""
        env = self.env
        n, inst = len(semantic), self.num_instances
        count = np.zeros((n, inst), np.int32)
        dsum = np.zeros((n, inst), np.float64)
        lo, hi = self.depth_range or (0.0, 1.0)
        scale = hi - lo if self.depth_range else 1.0
        _instance_histogram(
            semantic.reshape(n, -1), depth.reshape(n, -1), float(lo), float(scale), count, dsum
        )
        e, i = np.nonzero(count)
        cat = self.category_table[env.house[e], i]
        ok = (i > 0) & (cat >= 0) & (cat < NUM_OBJECT_CATEGORIES) & keep[e]
        e, i, cat = e[ok], i[ok], cat[ok]
        c = count[e, i]
        return np.stack([first_row + e, i, cat, c, dsum[e, i] / c], axis=1)

    def after(
        self, seen: dict, actions: np.ndarray, info: dict, done: np.ndarray, keep: np.ndarray
    ) -> None:
        """Record the step from `seen` (what `before` returned) with its action and outcome;
        `keep` marks envs whose episode still counts (not a repeat after the queue wrapped)."""
        n = len(actions)
        first = self._count
        self.views.append(self._view_entries(seen["semantic"], seen["depth"], keep, first))
        self._count += n
        row = {k: v for k, v in seen.items() if k not in ("semantic", "depth")}
        row |= {
            "action": np.asarray(actions, np.int8),
            "collided": np.asarray(info["collided"]),
            "keep": np.array(keep, bool),
        }
        self.rows.append(row)
        if not done.any():
            return
        # The final pose of finished episodes (the env has reset them already).
        tilt = np.radians(self.env.config.sim.tilt_angle)
        pitch = seen["pitch"] + tilt * (actions == LOOK_UP) - tilt * (actions == LOOK_DOWN)
        last = {
            "episode": seen["episode"],
            "step": info["num_steps"],
            "position": info["position"].astype(np.float32),
            "yaw": info["yaw"].astype(np.float32),
            "pitch": np.clip(pitch, -MAX_PITCH, MAX_PITCH).astype(np.float32),
            "distance": info["distance_to_goal"].astype(np.float32),
            "floor": floors_of(
                self.floor_heights, seen_house(self.env, seen), info["position"][:, 1]
            ),
            "action": np.full(n, -1, np.int8),
            "collided": np.zeros(n, bool),
            "keep": np.array(keep, bool) & done,
        }
        self.rows.append(last)
        self._count += n

    def arrays(self, episode_ids: list[str]) -> dict[str, np.ndarray]:
        """The recorded rows of the kept episodes as the flat arrays of trajectories.npz."""
        rows = {k: np.concatenate([r[k] for r in self.rows]) for k in self.rows[0]}
        keep = rows.pop("keep")
        ids = np.flatnonzero(keep)
        order = ids[np.lexsort((rows["step"][ids], rows["episode"][ids]))]
        out = {k: v[order] for k, v in rows.items()}
        episode = out.pop("episode")
        out.pop("step")
        num = len(episode_ids)
        counts = np.bincount(episode, minlength=num)
        out["step_offset"] = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        # Views: renumber their row ids into the sorted order, drop those of dropped rows.
        new_row = np.full(self._count, -1, np.int64)
        new_row[order] = np.arange(len(order))
        views = np.concatenate(self.views) if self.views else np.zeros((0, 5))
        vrow = new_row[views[:, 0].astype(np.int64)]
        views, vrow = views[vrow >= 0], vrow[vrow >= 0]
        vorder = np.argsort(vrow, kind="stable")
        views, vrow = views[vorder], vrow[vorder]
        out["view_offset"] = np.concatenate(
            [[0], np.cumsum(np.bincount(vrow, minlength=len(order)))]
        ).astype(np.int64)
        out["view_instance"] = views[:, 1].astype(np.int32)
        out["view_category"] = views[:, 2].astype(np.int16)
        out["view_pixels"] = views[:, 3].astype(np.int32)
        out["view_distance"] = views[:, 4].astype(np.float32)
        out["floor"] = out["floor"].astype(np.int8)
        return out


def seen_house(env, seen: dict) -> np.ndarray:
    """House index of each env's recorded episode (the env may have moved on to the next)."""
    return env.episodes.house[seen["episode"]]


def _ragged(values: list[np.ndarray], dtype) -> tuple[np.ndarray, np.ndarray]:
    """Concatenated values and their (n + 1,) offsets."""
    offsets = np.concatenate([[0], np.cumsum([len(v) for v in values])]).astype(np.int64)
    flat = np.concatenate(values).astype(dtype) if values else np.zeros(0, dtype)
    return flat, offsets


def episode_context(env, final_positions: list[np.ndarray]) -> dict[str, np.ndarray]:
    """Per-episode arrays of the env's dataset: goal category, annotated goal instances, view
    points (reachable or not), floors of the start and of the nearest goal, reachable cells,
    and the objects within NEAR_END_RADIUS of each final pose."""
    ds = env.dataset
    t = env.episodes
    floors = floor_table(env.houses)
    reach = {}
    goals, near_inst, near_cat, near_dist = [], [], [], []
    out = {
        k: np.zeros(len(ds.episodes), np.int64)
        for k in (
            "goal_category",
            "num_floors",
            "start_floor",
            "goal_floor",
            "reachable_cells",
            "view_points",
            "unreachable_view_points",
        )
    }
    for i, ep in enumerate(ds.episodes):
        k = int(t.house[i])
        house, nav = env.houses[k], env.navs[k]
        if k not in reach:
            reach[k] = reachable_cells(house, nav)
        gs = ds.goals_of(ep)
        goals.append(np.array([g.object_id for g in gs], np.int64))
        vp = np.concatenate([g.view_points for g in gs]) if gs else np.zeros((0, 3))
        nodes = nav.nodes_at(vp)
        vp_floor = floors_of(floors, np.full(len(vp), k), vp[:, 1])
        start_floor = int(floors_of(floors, np.array([k]), t.start_position[i : i + 1, 1])[0])
        ok = nodes >= 0
        if len(np.unique(vp_floor[ok])) <= 1:
            goal_floor = int(vp_floor[ok][0]) if ok.any() else start_floor
        else:  # goals on several floors: the geodesically nearest view point decides
            start = nav.nodes_at(t.start_position[i : i + 1])
            dist = nav.distances_from(start[start >= 0])
            goal_floor = int(vp_floor[ok][np.argmin(dist[nodes[ok]])])
        out["goal_category"][i] = GOAL_CATEGORIES.index(ep.object_category)
        out["num_floors"][i] = house.num_storeys
        out["start_floor"][i] = start_floor
        out["goal_floor"][i] = goal_floor
        out["reachable_cells"][i] = reach[k]
        out["view_points"][i] = len(vp)
        out["unreachable_view_points"][i] = int((~ok).sum())
        # Objects near the final pose: horizontal gap to their footprint, same floor.
        p = final_positions[i]
        box = house.instance_bbox.astype(np.float64)
        cat = house.instance_category
        gap = np.hypot(
            np.maximum(np.maximum(box[:, 0] - p[0], p[0] - box[:, 3]), 0.0),
            np.maximum(np.maximum(box[:, 2] - p[2], p[2] - box[:, 5]), 0.0),
        )
        same_floor = (box[:, 4] > p[1] + 0.05) & (box[:, 1] < p[1] + 2.0)
        near = (gap <= NEAR_END_RADIUS) & same_floor & (cat >= 0) & (cat < NUM_OBJECT_CATEGORIES)
        near[0] = False
        near_inst.append(np.flatnonzero(near))
        near_cat.append(cat[near])
        near_dist.append(gap[near])
    out["goal_instance"], out["goal_offset"] = _ragged(goals, np.int32)
    out["end_near_instance"], out["end_near_offset"] = _ragged(near_inst, np.int32)
    out["end_near_category"], _ = _ragged(near_cat, np.int16)
    out["end_near_distance"], _ = _ragged(near_dist, np.float32)
    for k in ("goal_category", "num_floors", "start_floor", "goal_floor"):
        out[k] = out[k].astype(np.int16)
    out["d0"] = t.d0.astype(np.float32)
    return out


def save_trajectories(path: str | os.PathLike, arrays: dict[str, np.ndarray]) -> Path:
    """Write trajectories.npz atomically (compressed)."""
    path = Path(path)
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.savez_compressed(fh, format_version=np.asarray(FORMAT_VERSION), **arrays)
    return path


@dataclass
class Trajectories:
    """A loaded trajectories.npz: flat arrays (see the module docstring) and accessors."""

    arrays: dict[str, np.ndarray]

    def __getitem__(self, key: str) -> np.ndarray:
        return self.arrays[key]

    @property
    def num_episodes(self) -> int:
        """Episodes recorded."""
        return len(self.arrays["step_offset"]) - 1

    def rows(self, i: int) -> slice:
        """Row range of episode i."""
        off = self.arrays["step_offset"]
        return slice(int(off[i]), int(off[i + 1]))

    def ragged(self, name: str, offsets: str, i: int) -> np.ndarray:
        """Episode i's part of a ragged per-episode array."""
        off = self.arrays[offsets]
        return self.arrays[name][int(off[i]) : int(off[i + 1])]

    def views(self, i: int) -> dict[str, np.ndarray]:
        """Instances in view over episode i's rows: arrays plus `row` (0-based step)."""
        r = self.rows(i)
        off = self.arrays["view_offset"]
        a, b = int(off[r.start]), int(off[r.stop])
        row = np.repeat(np.arange(r.stop - r.start), np.diff(off[r.start : r.stop + 1]))
        keys = ("instance", "category", "pixels", "distance")
        return {"row": row, **{k: self.arrays[f"view_{k}"][a:b] for k in keys}}


def load_trajectories(path: str | os.PathLike) -> Trajectories:
    """Read a trajectories.npz; TrajectoryFileError names the file and the problem."""
    path = Path(path)
    if not path.is_file():
        raise TrajectoryFileError(
            f"{path}: no such file (evaluations record it since issue 11; re-run `pirlnav eval`)"
        )
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as err:
        raise TrajectoryFileError(f"{path}: not a readable trajectories file ({err})") from None
    version = int(arrays.get("format_version", -1))
    if version != FORMAT_VERSION:
        raise TrajectoryFileError(f"{path}: format version {version}, expected {FORMAT_VERSION}")
    need = ("step_offset", "position", "action", "distance", "floor", "view_offset", "success")
    missing = [k for k in need if k not in arrays]
    if missing:
        raise TrajectoryFileError(f"{path}: missing arrays {', '.join(missing)}")
    return Trajectories(arrays)
