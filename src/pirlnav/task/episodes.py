"""ObjectNav episodes in a house: goal instances, their view points, and sampled starts.

View points follow Habitat (REFERENCE.md): navigable positions within 1 m of a goal instance
from which it is visible, here judged by casting rays from the camera (0.88 m) to a sample of
the instance's voxels; `iou` is the fraction of those rays that reach it. The goal distance
of an episode is the geodesic distance to the nearest view point of its category.

Two samplers (EpisodeConfig.sampler). `habitat` (benchmark v2) follows Habitat's generators:
a start uniform over the navigable floor, 1-30 m geodesic from the nearest view point, nearly
straight paths (geodesic / Euclidean < 1.1) kept with probability 20 (r - 0.98)^2, on an
island of radius >= 1.5 m; each house's candidates per category are then dealt out so that
the split's categories come out equal (`balance_categories`). `v1` is benchmark v1's sampler,
kept unchanged so that v1's files can be made again bit for bit.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

import numpy as np

from pirlnav.config import EpisodeConfig, SimConfig, TaskConfig
from pirlnav.sim.agent import NavBank, build_nav_bank, geodesic_distance
from pirlnav.sim.categories import CATEGORIES, GOAL_CATEGORIES, ROOM_TYPES
from pirlnav.sim.house import GENERATOR_VERSION, GENERATOR_VERSIONS, House
from pirlnav.sim.navmesh import NavGrid
from pirlnav.sim.render import cast_rays
from pirlnav.sim.world import WorldBank, build_world_bank

SPLIT_SEED_OFFSET = {"train": 0, "val": 1_000_000, "test": 2_000_000}
"""Houses of a split have seeds offset + 0, 1, 2, ...: the splits never share a house."""
TARGETS_PER_GOAL = 24


def split_seeds(split: str, num_houses: int, start: int = 0) -> list[int]:
    """House seeds of a split; ValueError for an unknown split."""
    if split not in SPLIT_SEED_OFFSET:
        raise ValueError(f"unknown split {split!r}; known: {', '.join(SPLIT_SEED_OFFSET)}")
    if num_houses < 0 or start < 0 or start + num_houses > 1_000_000:
        raise ValueError(f"house range [{start}, {start + num_houses}) is outside 0..1,000,000")
    return [SPLIT_SEED_OFFSET[split] + start + i for i in range(num_houses)]


SCENE_FORMATS = ("embedded", "glb")
"""`scene_id` forms: the embedded house's name, or the `.glb` that `export-scene` writes."""


def scene_id(
    house: House | str, scene_format: str = "embedded", version: int = GENERATOR_VERSION
) -> str:
    """Habitat `scene_id` of a house (or of a house name made by generator `version`),
    `embedded/vVERSION/NAME`, plus `.glb` in the glb format: the file `pirlnav export-scene`
    writes, to be put in a scenes folder's embedded/vVERSION/."""
    if scene_format not in SCENE_FORMATS:
        raise ValueError(
            f"unknown scene format {scene_format!r}; known: {', '.join(SCENE_FORMATS)}"
        )
    name, version = (house, version) if isinstance(house, str) else (house.name, house.version)
    return f"embedded/v{version}/{name}{'.glb' if scene_format == 'glb' else ''}"


def scene_name(scene: str) -> str:
    """A scene id's name: its basename without extensions (`TEEsavR23oF.basis.glb` ->
    `TEEsavR23oF`, `embedded/v1/S-000001.glb` -> `S-000001`); Habitat names content files so."""
    return os.path.basename(scene).split(".")[0]


def parse_house_name(name: str) -> tuple[str, int]:
    """(preset, seed) of a house name such as `S-000001`; ValueError otherwise."""
    preset, _, seed = name.rpartition("-")
    if not preset or not seed.isdigit():
        raise ValueError(f"{name!r} does not name an embedded house (PRESET-SEED)")
    return preset, int(seed)


def parse_scene_id(scene: str) -> tuple[str, int]:
    """(preset, seed) of a scene id written by `scene_id`; ValueError otherwise."""
    preset, seed, _ = parse_scene(scene)
    return preset, seed


def parse_scene(scene: str) -> tuple[str, int, int]:
    """(preset, seed, generator version) of a scene id written by `scene_id`; ValueError
    otherwise (not an embedded house, or of no known generator version)."""
    try:
        preset, seed = parse_house_name(scene_name(scene))
    except ValueError:
        raise ValueError(
            f"scene id {scene!r} does not name an embedded house (PRESET-SEED)"
        ) from None
    parts = f"/{scene}".split("/")
    versions = [int(p[1:]) for p in parts[:-1] if p[:1] == "v" and p[1:].isdigit()]
    if not versions or versions[-1] not in GENERATOR_VERSIONS:
        known = ", ".join(f"v{v}" for v in GENERATOR_VERSIONS)
        raise ValueError(f"scene id {scene!r} is not of a known house generator ({known})")
    return preset, int(seed), versions[-1]


def yaw_to_quaternion(yaw: float) -> list[float]:
    """Habitat rotation [x, y, z, w] of a heading about +y."""
    return [0.0, math.sin(yaw / 2.0), 0.0, math.cos(yaw / 2.0)]


def quaternion_to_yaw(q: list[float] | np.ndarray) -> float:
    """Heading about +y of a Habitat rotation [x, y, z, w] (other components ignored)."""
    x, y, z, w = (float(v) for v in q)
    return math.atan2(2.0 * (w * y + x * z), 1.0 - 2.0 * (y * y + x * x))


@dataclass
class Goal:
    """One goal object instance and its view points (Habitat's ObjectGoal)."""

    object_id: int | str
    """Instance id (an int in the embedded houses; kept as the file has it otherwise)."""
    object_name: str
    object_category: str
    position: np.ndarray
    """float[3]: centre of the instance's bounding box."""
    radius: float
    room_id: int
    room_name: str
    view_points: np.ndarray
    """float[V, 3]: navigable positions (on the walking plane) it is visible from."""
    view_point_iou: np.ndarray
    """float[V]: fraction of rays to the instance that reach it from each view point."""
    raw: dict | None = field(default=None, repr=False, compare=False)
    """The Habitat dict it was read from, if any (written back unchanged where unchanged)."""


@dataclass
class Episode:
    """One ObjectNav episode (Habitat's ObjectGoalNavEpisode, goals looked up by category)."""

    episode_id: str
    scene_id: str
    start_position: np.ndarray
    """float[3]: start foot position."""
    start_yaw: float
    """Start heading about +y, radians (stored as the quaternion `start_rotation`)."""
    object_category: str
    geodesic_distance: float
    """d0: geodesic distance from the start to the nearest view point (m)."""
    euclidean_distance: float = 0.0
    start_room: str | None = None
    info: dict = field(default_factory=dict)
    raw: dict | None = field(default=None, repr=False, compare=False)
    """The Habitat dict it was read from, if any (written back unchanged where unchanged)."""


def find_goals(
    house: House, nav: NavGrid, bank: WorldBank, k: int, sim: SimConfig, task: TaskConfig
) -> dict[str, list[Goal]]:
    """Goal instances of every goal category in house k of `bank`, each with view points."""
    nodes = np.flatnonzero(nav.navigable.ravel())
    node_pos = nav.node_positions(nodes)
    rng = np.random.default_rng([house.version, house.seed, 7])
    goals: dict[str, list[Goal]] = {}
    for inst in range(1, len(house.instance_category)):
        cat = int(house.instance_category[inst])
        if cat < 0 or cat >= len(GOAL_CATEGORIES):
            continue
        bbox = house.instance_bbox[inst].astype(np.float64)
        floor_y = house.floor_height(house.storey_at(bbox[1]))
        gap_x = np.maximum(np.maximum(bbox[0] - node_pos[:, 0], node_pos[:, 0] - bbox[3]), 0.0)
        gap_z = np.maximum(np.maximum(bbox[2] - node_pos[:, 2], node_pos[:, 2] - bbox[5]), 0.0)
        near = (np.hypot(gap_x, gap_z) <= task.view_point_radius) & (
            np.abs(node_pos[:, 1] - floor_y) < 0.5 * sim.max_climb
        )
        if not near.any():
            continue
        voxels = np.argwhere(house.instance == inst)
        pick = rng.choice(len(voxels), size=min(TARGETS_PER_GOAL, len(voxels)), replace=False)
        targets = house.voxel_center(voxels[pick])
        cams = node_pos[near] + np.array([0.0, sim.camera_height, 0.0])
        origins = np.repeat(cams, len(targets), axis=0)
        dirs = np.tile(targets, (len(cams), 1)) - origins
        _, hit = cast_rays(bank, k, origins, dirs)
        seen = (hit == inst).reshape(len(cams), len(targets)).mean(axis=1)
        visible = seen > 0
        if not visible.any():
            continue
        room = int(house.instance_room[inst])
        name = CATEGORIES[cat]
        goals.setdefault(name, []).append(
            Goal(
                object_id=inst,
                object_name=f"{name}_{inst}",
                object_category=name,
                position=0.5 * (bbox[:3] + bbox[3:]),
                radius=float(0.5 * np.linalg.norm(bbox[3:] - bbox[:3])),
                room_id=room,
                room_name=ROOM_TYPES[house.room_type[room]] if room >= 0 else "",
                view_points=node_pos[near][visible],
                view_point_iou=seen[visible],
            )
        )
    return goals


def goal_field(nav: NavGrid, goals: list[Goal]) -> np.ndarray:
    """Per-node geodesic distance (m) to the nearest view point of any of `goals`."""
    points = np.concatenate([g.view_points for g in goals]) if goals else np.zeros((0, 3))
    return points_field(nav, points)


def points_field(nav: NavGrid, points: np.ndarray) -> np.ndarray:
    """Per-node geodesic distance (m) to the nearest of `points` (float[P, 3])."""
    sources = nav.nodes_at(points)
    return nav.distances_from(sources[sources >= 0])


GOAL_FLOORS = ("any", "other", "same")
"""`EpisodeConfig.goal_floor`'s choices."""
SAMPLERS = ("habitat", "v1")
"""`EpisodeConfig.sampler`'s choices."""


def check_episode_config(cfg: EpisodeConfig) -> None:
    """ValueError (one line) for a sampler or goal floor that is not known."""
    if cfg.sampler not in SAMPLERS:
        raise ValueError(f"unknown episode sampler {cfg.sampler!r}; known: {', '.join(SAMPLERS)}")
    if cfg.goal_floor not in GOAL_FLOORS:
        raise ValueError(
            f"goal_floor must be one of {', '.join(GOAL_FLOORS)}, got {cfg.goal_floor!r}"
        )


def island_radius(nav: NavGrid) -> float:
    """Radius (m) of the navigable island about its nodes' centroid: habitat-sim's
    `island_radius` (the smallest circle about the island's vertex centroid that holds it).
    The grid keeps only its largest island (build_navgrid), so a house has one value."""
    pos = nav.node_positions(np.flatnonzero(nav.navigable.ravel()))
    if len(pos) == 0:
        return 0.0
    return float(np.max(np.linalg.norm(pos - pos.mean(axis=0), axis=1)))


def straightness_rate(ratio: np.ndarray, threshold: float) -> np.ndarray:
    """Probability of keeping a start of geodesic / Euclidean distance `ratio`: 1 from
    `threshold` on, else Habitat's `_ratio_sample_rate`, 20 (r - 0.98)^2 (0.008 at r = 1,
    0.288 at r = 1.1), taken as 0 below r = 0.98, where Habitat's formula would rise again."""
    r = np.asarray(ratio, np.float64)
    return np.where(r >= threshold, 1.0, 20.0 * (np.maximum(r, 0.98) - 0.98) ** 2)


def field_with_sources(nav: NavGrid, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(per-node geodesic distance to the nearest of `points`, node id of that nearest point,
    -1 where none is reachable)."""
    from scipy.sparse import csgraph

    src = np.unique(nav.nodes_at(points))
    src = src[src >= 0]
    n = nav.graph.shape[0]
    if len(src) == 0:
        return np.full(n, np.inf, np.float32), np.full(n, -1, np.int64)
    dist, _, sources = csgraph.dijkstra(
        nav.graph, directed=False, indices=src, min_only=True, return_predecessors=True
    )
    return dist.astype(np.float32), sources.astype(np.int64)


def _start_nodes(house: House, nav: NavGrid, cfg: EpisodeConfig):
    """What both samplers start from (after checking cfg): the grid's nav bank, its navigable
    nodes and their positions, which of them lie on a storey floor (not on a flight), and
    each one's storey where cfg.goal_floor needs it (else None)."""
    check_episode_config(cfg)
    nav_bank: NavBank = build_nav_bank([nav])
    nodes = np.flatnonzero(nav.navigable.ravel())
    node_pos = nav.node_positions(nodes)
    floors = np.array([house.floor_height(s) for s in range(house.num_storeys)])
    on_floor = np.min(np.abs(node_pos[:, 1:2] - floors[None]), axis=1) < 1e-6
    node_floor = house.storeys_at(node_pos[:, 1]) if cfg.goal_floor != "any" else None
    return nav_bank, nodes, node_pos, on_floor, node_floor


def habitat_candidates(
    house: House,
    nav: NavGrid,
    goals: dict[str, list[Goal]],
    rng: np.random.Generator,
    cfg: EpisodeConfig,
    count: int,
) -> dict[str, list[Episode]]:
    """`count` episodes for each goal category that has a valid start, in a random order of
    the categories (`balance_categories` breaks ties in it), each drawn as Habitat's
    generators draw a start: uniform over the navigable storey floors (not the stairs), with
    its geodesic distance d to the nearest view point within [min_distance, max_distance],
    kept with probability `straightness_rate(d / e)` (e: the straight-line distance to that
    view point) and only on an island of radius >= island_radius; the heading is uniform.
    Drawing in proportion to the keep probability is Habitat's draw-and-reject loop, less its
    retry cap. `goal_floor` filters the starts as in `sample_episodes`."""
    nav_bank, nodes, node_pos, on_floor, node_floor = _start_nodes(house, nav, cfg)
    if island_radius(nav) < cfg.island_radius:
        return {}
    zeros = np.zeros(len(nodes), np.int64)
    out: dict[str, list[Episode]] = {}
    for name in [sorted(goals)[i] for i in rng.permutation(len(goals))]:
        cat_goals = goals[name]
        points = np.concatenate([g.view_points for g in cat_goals])
        fld, source = field_with_sources(nav, points)
        d = geodesic_distance(nav_bank, zeros, node_pos, fld, zeros)
        nearest = nav.node_positions(np.maximum(source[nodes], 0))
        euclid = np.linalg.norm(node_pos - nearest, axis=1)
        ok = on_floor & np.isfinite(d) & (d >= cfg.min_distance) & (d <= cfg.max_distance)
        ok &= source[nodes] >= 0
        if cfg.goal_floor != "any":
            goal_floor = nearest_goal_floor(nav_bank, nav, house, node_pos, cat_goals)
            ok &= (
                (goal_floor != node_floor)
                if cfg.goal_floor == "other"
                else (goal_floor == node_floor)
            )
        weight = np.where(
            ok, straightness_rate(d / np.maximum(euclid, 1e-9), cfg.straightness_ratio), 0.0
        )
        if weight.sum() <= 0:
            continue
        picks = rng.choice(len(nodes), size=count, p=weight / weight.sum())
        episodes = []
        for j in picks:
            room = room_at(house, node_pos[j])
            episodes.append(
                Episode(
                    episode_id="",
                    scene_id=scene_id(house),
                    start_position=node_pos[j],
                    start_yaw=float(rng.uniform(-math.pi, math.pi)),
                    object_category=name,
                    geodesic_distance=float(d[j]),
                    euclidean_distance=float(euclid[j]),
                    start_room=ROOM_TYPES[house.room_type[room]] if room >= 0 else None,
                )
            )
        out[name] = episodes
    return out


def balance_categories(
    candidates: list[dict[str, list[Episode]]],
    per_house: int,
    counts: dict[str, int] | None = None,
) -> list[list[Episode]]:
    """Deal out `per_house` episodes to each house (in order) from its candidates by category
    (`habitat_candidates`): each episode goes to the house's category with the fewest
    episodes so far over all houses dealt (`counts`, updated in place; ties in the order of
    the house's candidates). The categories of a split so stay equal wherever the houses
    allow, and a split's first houses get the same episodes whatever follows them."""
    counts = {} if counts is None else counts
    out = []
    for cands in candidates:
        taken = dict.fromkeys(cands, 0)
        episodes = []
        for _ in range(per_house if cands else 0):
            name = min(cands, key=lambda c: counts.get(c, 0))  # first of the ties
            episodes.append(cands[name][taken[name]])
            taken[name] += 1
            counts[name] = counts.get(name, 0) + 1
        out.append(episodes)
    return out


def nearest_goal_floor(
    nav_bank: NavBank, nav: NavGrid, house: House, node_pos: np.ndarray, goals: list[Goal]
) -> np.ndarray:
    """For each position in `node_pos`, the storey (`House.storeys_at`, the evaluator's rule)
    of the geodesically nearest view point of `goals`; -1 where none is reachable."""
    points = np.concatenate([g.view_points for g in goals])
    point_floor = house.storeys_at(points[:, 1])
    zeros = np.zeros(len(node_pos), np.int64)
    d = np.full((house.num_storeys, len(node_pos)), np.inf)
    for f in np.unique(point_floor):
        fld = points_field(nav, points[point_floor == f])
        d[f] = geodesic_distance(nav_bank, zeros, node_pos, fld, zeros)
    return np.where(np.isfinite(d).any(axis=0), np.argmin(d, axis=0), -1)


def room_at(house: House, position: np.ndarray) -> int:
    """Index of the room whose floor rectangle holds a position on its storey, or -1."""
    x, y, z = (float(v) for v in position)
    for r in range(len(house.room_type)):
        x0, z0, x1, z1 = house.room_rect[r]
        if (
            x0 <= x <= x1
            and z0 <= z <= z1
            and abs(house.floor_height(house.room_storey[r]) - y) < 0.5
        ):
            return r
    return -1


def sample_episodes(
    house: House,
    nav: NavGrid,
    goals: dict[str, list[Goal]],
    rng: np.random.Generator,
    cfg: EpisodeConfig,
    first_id: int = 0,
) -> list[Episode]:
    """Episodes with a start on a storey floor whose goal category is present and reachable
    (and, with cfg.goal_floor, whose nearest goal is on another storey or on the same one)."""
    nav_bank, nodes, node_pos, on_floor, node_floor = _start_nodes(house, nav, cfg)
    per_category = {}
    for name, cat_goals in goals.items():
        fld = goal_field(nav, cat_goals)
        d = geodesic_distance(
            nav_bank, np.zeros(len(nodes), np.int64), node_pos, fld, np.zeros(len(nodes))
        )
        ok = on_floor & np.isfinite(d) & (d >= cfg.min_distance) & (d <= cfg.max_distance)
        if cfg.goal_floor != "any":
            goal_floor = nearest_goal_floor(nav_bank, nav, house, node_pos, cat_goals)
            ok &= (
                (goal_floor != node_floor)
                if cfg.goal_floor == "other"
                else (goal_floor == node_floor)
            )
        if ok.any():
            per_category[name] = (np.flatnonzero(ok), d, cat_goals)
    if not per_category:
        return []
    names = sorted(per_category)
    episodes = []
    for i in range(cfg.episodes_per_house):
        name = names[int(rng.integers(len(names)))]
        candidates, d, cat_goals = per_category[name]
        j = int(candidates[rng.integers(len(candidates))])
        start = node_pos[j]
        nearest = np.concatenate([g.view_points for g in cat_goals])
        room = room_at(house, start)
        episodes.append(
            Episode(
                episode_id=str(first_id + i),
                scene_id=scene_id(house),
                start_position=start,
                start_yaw=float(rng.uniform(-math.pi, math.pi)),
                object_category=name,
                geodesic_distance=float(d[j]),
                euclidean_distance=float(np.min(np.linalg.norm(nearest - start, axis=1))),
                start_room=ROOM_TYPES[house.room_type[room]] if room >= 0 else None,
            )
        )
    return episodes


def house_candidates(
    house: House,
    nav: NavGrid,
    sim: SimConfig,
    task: TaskConfig,
    cfg: EpisodeConfig,
    categories: tuple[str, ...] | None = None,
) -> tuple[dict[str, list[Episode]], dict[str, list[Goal]]]:
    """(`habitat_candidates` with cfg.episodes_per_house per category, goals) of one house,
    deterministic from its seed; `categories` limits the goal categories."""
    goals = house_goals(house, nav, sim, task, categories)
    rng = np.random.default_rng([house.version, house.seed, 11])
    return habitat_candidates(house, nav, goals, rng, cfg, cfg.episodes_per_house), goals


def house_goals(
    house: House,
    nav: NavGrid,
    sim: SimConfig,
    task: TaskConfig,
    categories: tuple[str, ...] | None = None,
) -> dict[str, list[Goal]]:
    """The goals by category of one house, limited to `categories` (None: all present)."""
    goals = find_goals(house, nav, build_world_bank([house]), 0, sim, task)
    if categories is not None:
        goals = {c: g for c, g in goals.items() if c in categories}
    return goals


def number(episodes: list[Episode], first_id: int) -> list[Episode]:
    """The episodes with ids first_id, first_id + 1, ... in order."""
    from dataclasses import replace

    return [replace(e, episode_id=str(first_id + i)) for i, e in enumerate(episodes)]


def house_episodes(
    house: House,
    nav: NavGrid,
    sim: SimConfig,
    task: TaskConfig,
    cfg: EpisodeConfig,
    first_id: int = 0,
    categories: tuple[str, ...] | None = None,
) -> tuple[list[Episode], dict[str, list[Goal]]]:
    """Goals and sampled episodes of one house, deterministic from its seed (with the
    `habitat` sampler its categories balanced within the house; a split balances them over
    its houses: task.dataset.dataset_from_house_seeds).

    `categories` limits the episodes' goal categories (default: every goal category present).
    """
    check_episode_config(cfg)
    if cfg.sampler == "habitat":
        cands, goals = house_candidates(house, nav, sim, task, cfg, categories)
        return number(balance_categories([cands], cfg.episodes_per_house)[0], first_id), goals
    goals = house_goals(house, nav, sim, task, categories)
    rng = np.random.default_rng([house.version, house.seed, 11])
    return sample_episodes(house, nav, goals, rng, cfg, first_id), goals
