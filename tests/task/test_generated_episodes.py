"""Episodes in generated houses: determinism, every goal reachable, stairs climbable."""

import numpy as np
import pytest

from pirlnav.config import EpisodeConfig, SimConfig, TaskConfig
from pirlnav.sim.agent import MOVE_FORWARD, build_nav_bank, step_agents
from pirlnav.sim.categories import CATEGORY_ID
from pirlnav.sim.generate import generate_house
from pirlnav.sim.navmesh import build_navgrid
from pirlnav.task.episodes import goal_field, house_episodes, split_seeds

CFG = EpisodeConfig(episodes_per_house=12)


def episodes_of(preset, seed):
    house = generate_house(preset, seed)
    nav = build_navgrid(house)
    eps, goals = house_episodes(house, nav, SimConfig(), TaskConfig(), CFG)
    return house, nav, eps, goals


@pytest.mark.parametrize("preset,seeds", [("S", range(4)), ("M", range(3))])
def test_every_episode_is_solvable(preset, seeds):
    for seed in split_seeds("val", 1, seeds.start) + list(seeds):
        house, nav, eps, goals = episodes_of(preset, seed)
        assert eps, f"{house.name}: no episode"
        for ep in eps:
            assert np.isfinite(ep.geodesic_distance)
            assert CFG.min_distance <= ep.geodesic_distance <= CFG.max_distance
            start = nav.nodes_at(ep.start_position[None])[0]
            assert start >= 0, "start off the navigable area"
            field = goal_field(nav, goals[ep.object_category])
            assert np.isfinite(field[start])
            for g in goals[ep.object_category]:
                assert len(g.view_points) > 0
                gap = np.maximum(
                    np.maximum(
                        house.instance_bbox[g.object_id][[0, 2]] - g.view_points[:, [0, 2]],
                        g.view_points[:, [0, 2]] - house.instance_bbox[g.object_id][[3, 5]],
                    ),
                    0,
                )
                assert np.all(np.hypot(gap[:, 0], gap[:, 1]) <= 1.0 + 1e-6)


def test_same_seed_same_episodes():
    _, _, a, _ = episodes_of("S", 3)
    _, _, b, _ = episodes_of("S", 3)
    assert [(e.object_category, tuple(e.start_position), e.start_yaw) for e in a] == [
        (e.object_category, tuple(e.start_position), e.start_yaw) for e in b
    ]


def test_splits_are_disjoint():
    assert not set(split_seeds("train", 1000)) & set(split_seeds("val", 1000))
    assert not set(split_seeds("val", 1000)) & set(split_seeds("test", 1000))
    with pytest.raises(ValueError, match="unknown split"):
        split_seeds("dev", 3)


def two_storey_house():
    for seed in range(40):
        house = generate_house("M", seed)
        if house.num_storeys == 2:
            return house
    pytest.skip("no two-storey M house in seeds 0..39")


def test_stairs_are_climbable_by_walking():
    house = two_storey_house()
    nav = build_navgrid(house)
    stairs = np.flatnonzero(house.instance_category == CATEGORY_ID["stairs"])
    assert len(stairs)
    box = house.instance_bbox[stairs[0]].astype(float)
    long_axis = 0 if box[3] - box[0] > box[5] - box[2] else 2
    mid = 0.5 * (box[:3] + box[3:])

    def point(side, outside):
        p = mid.copy()
        edge = box[long_axis] if side < 0 else box[long_axis + 3]
        p[long_axis] = edge + side * outside
        return p

    def step_height(side):  # walking-plane height of the flight's end step
        p = point(side, -0.15)
        ix, iz = ((p - house.origin) / house.voxel_size).astype(int)[[0, 2]]
        return nav.height[0, ix, iz]

    low_side = -1 if step_height(-1) < step_height(1) else 1
    low, high = point(low_side, 0.4), point(-low_side, 0.4)
    low[1] = 0.0
    assert nav.nodes_at(low[None])[0] >= 0, "the foot of the stairs is not navigable"
    d = high - low
    yaw = np.arctan2(-d[0], -d[2])  # forward is (-sin yaw, -cos yaw)
    bank = build_nav_bank([nav])
    pos, y, t = low[None].copy(), np.array([yaw]), np.zeros(1)
    heights = []
    for _ in range(40):
        step_agents(bank, np.array([MOVE_FORWARD]), np.zeros(1, np.int64), pos, y, t)
        heights.append(pos[0, 1])
    assert max(heights) == pytest.approx(house.floor_height(1), abs=1e-6)
    assert np.all(np.diff(heights) >= -1e-9)  # never steps down while climbing


def test_episodes_sampled_in_processes_are_those_of_one(tmp_path):
    from pirlnav.task.dataset import dataset_from_house_seeds, dataset_from_houses

    seeds = split_seeds("train", 6)
    one = dataset_from_house_seeds(tmp_path / "h1", "S", seeds, 4, workers=1)
    two = dataset_from_house_seeds(tmp_path / "h2", "S", seeds, 4, workers=2)  # generates
    again = dataset_from_house_seeds(tmp_path / "h2", "S", seeds, 4, workers=2)  # loads
    ref, _ = dataset_from_houses((generate_house("S", s) for s in seeds), 4)

    def key(d):
        return [
            (
                e.episode_id,
                e.scene_id,
                e.object_category,
                tuple(e.start_position),
                e.start_yaw,
                e.geodesic_distance,
            )
            for e in d.episodes
        ]

    assert key(one) == key(two) == key(again) == key(ref)
    assert [e.episode_id for e in ref.episodes] == [str(i) for i in range(len(ref.episodes))]
    assert len({e.scene_id for e in ref.episodes}) == len(seeds)
    assert one.goals_by_category.keys() == two.goals_by_category.keys()
    assert two.goals_by_category.keys() == ref.goals_by_category.keys()
    for k, goals in ref.goals_by_category.items():
        assert [g.object_id for g in goals] == [g.object_id for g in two.goals_by_category[k]]
    from pirlnav.sim.house import house_path

    assert all(house_path(tmp_path / "h2", "S", s).exists() for s in seeds)  # the workers cached


def nearest_goal_storey(house, nav, ep, goals) -> tuple[int, int]:
    """(start storey, storey of the geodesically nearest view point) the way the evaluator's
    trajectories judge it (`evaluate.trajectory.episode_context`)."""
    points = np.concatenate([g.view_points for g in goals[ep.object_category]])
    nodes = nav.nodes_at(points)
    dist = nav.distances_from(nav.nodes_at(ep.start_position[None]))
    best = points[nodes >= 0][np.argmin(dist[nodes[nodes >= 0]])]
    return house.storey_at(float(ep.start_position[1])), house.storey_at(float(best[1]))


def test_goal_floor_picks_the_episodes_that_need_the_stairs():
    from dataclasses import replace

    counts = {"any": [0, 0], "other": [0, 0], "same": [0, 0]}  # [needing stairs, not]
    for seed in range(3):  # M houses; a one-storey one gives no `other` episodes
        house = generate_house("M", seed)
        nav = build_navgrid(house)
        for rule, n in counts.items():
            eps, goals = house_episodes(
                house, nav, SimConfig(), TaskConfig(), replace(CFG, goal_floor=rule)
            )
            for ep in eps:
                start, goal = nearest_goal_storey(house, nav, ep, goals)
                n[start == goal] += 1
    assert counts["other"][0] > 0 and counts["other"][1] == 0
    assert counts["same"][0] == 0 and counts["same"][1] > 0
    assert counts["any"][0] > 0 and counts["any"][1] > 0  # Habitat's sampling mixes both
    house = generate_house("M", 0)
    with pytest.raises(ValueError, match="goal_floor must be one of"):
        house_episodes(
            house, build_navgrid(house), SimConfig(), TaskConfig(), replace(CFG, goal_floor="up")
        )


def test_storeys_at_is_storey_at_for_every_height():
    house = two_storey_house()
    floors = [house.floor_height(s) for s in range(house.num_storeys)]
    ys = np.linspace(floors[0] - 1.0, floors[-1] + 3.0, 97)
    rule = [max([s for s, f in enumerate(floors) if f <= y + 0.05], default=0) for y in ys]
    assert house.storeys_at(ys).tolist() == rule == [house.storey_at(y) for y in ys]
    assert house.num_storeys > 1 and len(set(rule)) == house.num_storeys
