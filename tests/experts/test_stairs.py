"""Every flight of 20 two-storey houses, climbed and descended from random headings by the
shortest-path expert's controller (the simulator's motion, no sliding, 30-degree turns)."""

import math

import numpy as np
import pytest

from pirlnav.config import EnvConfig
from pirlnav.evaluate.evaluator import OracleAgent, evaluate
from pirlnav.evaluate.stairs import flight_box
from pirlnav.sim.generate import generate_house
from pirlnav.sim.navmesh import build_navgrid
from pirlnav.task.dataset import EpisodeDataset, goal_key
from pirlnav.task.episodes import Episode, Goal, scene_id, split_seeds


def landing(house, nav, box, end: str, storey: int) -> np.ndarray:
    """A navigable point on `storey` 0.6 m beyond the flight's `end` (low or high x/z end of
    its long axis), on the flight's centre line."""
    axis = 0 if box[3] - box[0] > box[5] - box[2] else 2
    p = 0.5 * (box[:3] + box[3:])
    p[axis] = box[axis] - 0.6 if end == "low" else box[axis + 3] + 0.6
    p[1] = house.floor_height(storey)
    node = nav.nodes_at(p[None])[0]
    assert node >= 0, f"{house.name}: no landing at the {end} end on storey {storey}"
    return nav.node_positions(np.array([node]))[0]


def flight_ends(house, nav, box) -> tuple[np.ndarray, np.ndarray]:
    """(the landing at the foot of the flight on storey 0, the one at its head on storey 1):
    the ends whose treads are lowest and highest."""
    axis = 0 if box[3] - box[0] > box[5] - box[2] else 2
    mid = 0.5 * (box[:3] + box[3:])

    def tread(end):  # walking height just inside that end of the flight
        p = mid.copy()
        p[axis] = box[axis] + 0.05 if end == "low" else box[axis + 3] - 0.05
        ix, iz = np.floor((p - house.origin) / house.voxel_size).astype(int)[[0, 2]]
        return nav.height[:, ix, iz][nav.navigable[:, ix, iz]].max()

    foot = "low" if tread("low") < tread("high") else "high"
    head = "high" if foot == "low" else "low"
    return landing(house, nav, box, foot, 0), landing(house, nav, box, head, 1)


def target_disc(nav, point: np.ndarray, radius: float = 0.3) -> np.ndarray:
    """Navigable node positions on point's walking plane within `radius` of it: a goal the
    controller can stop on (a single point is finer than its 0.25 m steps)."""
    nodes = np.flatnonzero(nav.navigable.ravel())
    pos = nav.node_positions(nodes)
    near = (np.hypot(pos[:, 0] - point[0], pos[:, 2] - point[2]) <= radius) & (
        np.abs(pos[:, 1] - point[1]) < 1e-6
    )
    return pos[near]


def two_storey_houses(n: int, version: int = 2):
    out = []
    for seed in split_seeds("val", 200):
        house = generate_house("M", seed, version=version)
        if house.num_storeys == 2:
            out.append(house)
        if len(out) == n:
            return out
    pytest.skip("too few two-storey houses")


@pytest.mark.parametrize("version", [2, 1])
def test_every_flight_is_climbed_and_descended_from_random_headings(version):
    houses = two_storey_houses(20, version)
    rng = np.random.default_rng(0)
    episodes, goals = [], {}
    for house in houses:
        nav = build_navgrid(house)
        bottom, top = flight_ends(house, nav, flight_box(house))
        for k, (start, target) in enumerate(((bottom, top), (top, bottom)) * 2):
            cat = ("chair", "bed", "plant", "sofa")[k]  # one goal per episode, by category
            sid = scene_id(house)
            disc = target_disc(nav, target)
            goals[goal_key(sid, cat)] = [
                Goal(0, "target", cat, target, 0.3, -1, "", disc, np.ones(len(disc)))
            ]
            episodes.append(
                Episode(
                    str(len(episodes)), sid, start, float(rng.uniform(-math.pi, math.pi)), cat, 0.0
                )
            )
    results = evaluate(
        OracleAgent(),
        EpisodeDataset(episodes, goals),
        houses,
        EnvConfig(num_envs=16),
        record_paths=True,
    )
    failed = [r.episode_id for r in results if r.success < 1]
    assert not failed, f"SP failed to cross the flight in episodes {failed}"
    for ep, r in zip(episodes, results):  # every path really changed storey
        assert abs(r.path[-1][1] - ep.start_position[1]) == pytest.approx(2.6, abs=1e-6)
    assert len(results) == 80
