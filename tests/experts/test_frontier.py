"""The frontier-exploration expert: it succeeds, explores, uses only what it has observed,
is deterministic, gives up gracefully and (the stairs style) crosses flights of stairs."""

import dataclasses
import math

import numpy as np
import pytest

from pirlnav.config import EnvConfig, SimConfig
from pirlnav.experts.demos import turn_patterns
from pirlnav.experts.frontier import FE_STYLES, FrontierExpert
from pirlnav.sim.agent import MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT
from pirlnav.sim.categories import (
    CATEGORIES,
    CATEGORY_ID,
    DISTRACTOR_CATEGORIES,
    GOAL_CATEGORIES,
)
from pirlnav.sim.generate import generate_house
from pirlnav.task.dataset import EpisodeDataset, dataset_from_houses
from pirlnav.task.env import ObjectNavEnv
from pirlnav.task.episodes import split_seeds

SIM = SimConfig(height=64, width=64)


def make_dataset(preset, seeds, per_house):
    """Episodes of some generated houses, and the houses."""
    return dataset_from_houses((generate_house(preset, s) for s in seeds), per_house)


def run_episodes(ds, houses, seed=0, max_steps=500, style="grid"):
    """Each env runs one episode (env e the dataset's episode e) with the expert.

    Returns per env the actions, the episode-end info and the observations the expert saw.
    """
    n = len(ds.episodes)
    env = ObjectNavEnv(ds, houses, EnvConfig(num_envs=n, sim=SIM), shuffle=False)
    expert = FrontierExpert(n, SIM, seed=seed, **FE_STYLES[style])
    obs = env.reset()
    actions = [[] for _ in range(n)]
    seen = [[] for _ in range(n)]
    final = [None] * n
    for _ in range(max_steps):
        cats = env.semantic_category(obs["semantic"])
        act = expert.act(obs, cats, env.position[:, 1] - env.start_position[:, 1])
        for e in range(n):
            if final[e] is None:
                actions[e].append(int(act[e]))
                seen[e].append(
                    (
                        obs["depth"][e].copy(),
                        cats[e].copy(),
                        obs["gps"][e].copy(),
                        obs["compass"][e].copy(),
                    )
                )
        obs, _, done, info = env.step(act)
        for e in np.flatnonzero(done):
            if final[e] is None:
                final[e] = {k: float(info[k][e]) for k in ("success", "spl", "path_length")}
                final[e]["d0"] = float(env.episodes.d0[e])
        expert.reset(np.flatnonzero(done))
        if all(f is not None for f in final):
            break
    return actions, final, seen


@pytest.fixture(scope="module")
def s_val_runs():
    """Twelve episodes in four S validation houses, run by the expert."""
    ds, houses = make_dataset("S", split_seeds("val", 4), 3)
    return ds, houses, run_episodes(ds, houses)


def test_succeeds_on_most_episodes(s_val_runs):
    _, _, (_, final, _) = s_val_runs
    assert all(f is not None for f in final)
    success = np.mean([f["success"] for f in final])
    assert success >= 0.6, f"success {success:.2f} on {len(final)} S val episodes"


def _zigzags_and_inflections(actions):
    """Zig-zags (experts.demos.turn_patterns) and action changes within episodes, per step."""
    flat = np.concatenate([np.asarray(a, np.int64) for a in actions])
    offsets = np.cumsum([0, *(len(a) for a in actions)])
    changes = sum(int((np.diff(a) != 0).sum()) for a in actions)
    return turn_patterns(flat, offsets)["zigzag_share"], changes / len(flat)


def test_smooth_style_succeeds_with_fewer_zigzags_and_inflections(s_val_runs):
    ds, houses, (grid_actions, grid_final, _) = s_val_runs
    actions, final, _ = run_episodes(ds, houses, style="smooth")
    success = np.mean([f["success"] for f in final])
    assert success >= np.mean([f["success"] for f in grid_final]) - 0.1, success
    zig, change = _zigzags_and_inflections(actions)
    grid_zig, grid_change = _zigzags_and_inflections(grid_actions)
    assert zig < 0.5 * grid_zig, (zig, grid_zig)
    assert change < grid_change - 0.03, (change, grid_change)


def test_paths_explore_rather_than_go_straight(s_val_runs):
    _, _, (_, final, _) = s_val_runs
    ratio = np.mean([f["path_length"] / f["d0"] for f in final])
    assert ratio > 1.3, f"mean path length / d0 = {ratio:.2f}"


def test_same_seed_same_actions(s_val_runs):
    ds, houses, (actions, _, _) = s_val_runs
    again, _, _ = run_episodes(ds, houses, seed=0)
    assert again == actions


def without_farthest_furniture(house, start):
    """The house with the distractor furniture farthest from `start` removed."""
    cats = house.instance_category
    cand = [i for i in range(1, len(cats)) if CATEGORIES[cats[i]] in DISTRACTOR_CATEGORIES]
    centre = 0.5 * (house.instance_bbox[:, :3] + house.instance_bbox[:, 3:])
    far = max(cand, key=lambda i: math.hypot(*(centre[i] - start)[[0, 2]]))
    gone = house.instance == far
    return dataclasses.replace(
        house,
        material=np.where(gone, 0, house.material).astype(house.material.dtype),
        instance=np.where(gone, 0, house.instance).astype(house.instance.dtype),
    )


def test_acts_only_on_what_it_has_observed():
    """Two houses that differ only in one far piece of furniture: until the agent sees the
    difference it must act the same in both."""
    ds, (house,) = make_dataset("S", split_seeds("val", 1, start=2), 4)
    late = 0
    for episode in ds.episodes:
        one = EpisodeDataset([episode], ds.goals_by_category)
        changed = without_farthest_furniture(house, episode.start_position)
        assert not np.array_equal(changed.material, house.material)
        (a1,), _, (v1,) = run_episodes(one, [house])
        (a2,), _, (v2,) = run_episodes(one, [changed])
        n = min(len(v1), len(v2))
        same = [all(np.array_equal(p, q) for p, q in zip(v1[t], v2[t])) for t in range(n)]
        first = same.index(False) if False in same else n
        # Actions 0..first-1 (the last of them produced the first differing view) agree.
        assert a1[:first] == a2[:first], f"episode {episode.episode_id}"
        if 10 <= first < n:
            late += 1
    assert late, "no episode saw the change only after a while: the test proves nothing"


def test_reset_forgets_an_episode(s_val_runs):
    ds, houses, (actions, _, _) = s_val_runs
    env = ObjectNavEnv(ds, houses, EnvConfig(num_envs=1, sim=SIM), shuffle=False)
    expert = FrontierExpert(1, SIM, seed=0)
    for _ in range(2):  # the second run starts from a reset expert: same actions
        obs = env.reset()
        expert.reset(np.array([0]))
        got = []
        for _ in range(30):
            cats = env.semantic_category(obs["semantic"])
            a = expert.act(obs, cats, env.position[:, 1] - env.start_position[:, 1])
            got.append(int(a[0]))
            obs, _, done, _ = env.step(a)
            if done[0]:
                break
        assert got == actions[0][: len(got)]


def test_gives_up_when_boxed_in():
    """A wall 0.9 m away in every direction and no floor: it must end with STOP."""
    expert = FrontierExpert(1, SIM, seed=0)
    depth = np.full((1, 64, 64, 1), (0.9 - 0.5) / 4.5, np.float32)
    cats = np.full((1, 64, 64), -1, np.int32)
    compass = 0.0
    for _ in range(500):
        obs = {
            "depth": depth,
            "gps": np.zeros((1, 2), np.float32),
            "compass": np.array([[compass]], np.float32),
            "objectgoal": np.array([[1]]),
        }
        a = int(expert.act(obs, cats, np.zeros(1))[0])
        assert a in (STOP, MOVE_FORWARD, TURN_LEFT, TURN_RIGHT)
        if a == STOP:
            break
        turn = {TURN_LEFT: 1, TURN_RIGHT: -1}.get(a, 0) * math.radians(30)
        compass = (compass + turn + math.pi) % (2 * math.pi) - math.pi
    assert a == STOP


def test_rejects_images_of_the_wrong_size():
    expert = FrontierExpert(2, SIM)
    obs = {
        "depth": np.zeros((2, 32, 32, 1), np.float32),
        "gps": np.zeros((2, 2)),
        "compass": np.zeros((2, 1)),
        "objectgoal": np.zeros((2, 1), np.int64),
    }
    with pytest.raises(ValueError, match="64x64"):
        expert.act(obs, np.zeros((2, 32, 32), np.int32), np.zeros(2))


def flight_ends(house):
    """(x, z) of the bottom and top ends of a house's flight of stairs (mid-width)."""
    sid = int(np.flatnonzero(house.instance_category == CATEGORY_ID["stairs"])[0])
    vox = np.stack(np.nonzero(house.instance == sid), axis=1)
    pos = house.origin + (vox + 0.5) * house.voxel_size
    b = house.instance_bbox[sid]
    axis = 0 if b[3] - b[0] > b[5] - b[2] else 2  # the flight runs along its long side
    first = pos[pos[:, axis] < b[axis] + 0.3, 1].max()
    last = pos[pos[:, axis] > b[axis + 3] - 0.3, 1].max()
    mid = np.array([(b[0] + b[3]) / 2, (b[2] + b[5]) / 2])
    half = np.zeros(2)
    half[axis // 2] = 0.5 * (b[axis + 3] - b[axis]) * (1.0 if last > first else -1.0)
    return mid - half, mid + half


def stair_runs(style, dataset, houses, targets, steps):
    """Per episode the first step at which the agent stands on its target floor, else -1."""
    n = len(dataset.episodes)
    env = ObjectNavEnv(dataset, houses, EnvConfig(num_envs=n, sim=SIM), shuffle=False)
    expert = FrontierExpert(n, SIM, seed=0, **FE_STYLES[style])
    obs = env.reset()
    arrived = np.full(n, -1)
    ended = np.zeros(n, bool)  # a STOP (it gave up) ends an episode short of its floor
    for t in range(steps):
        cats = env.semantic_category(obs["semantic"])
        # A goal category the semantic map never holds: the test is the flight, not the goal.
        seen = dict(obs, objectgoal=np.full((n, 1), len(GOAL_CATEGORIES)))
        act = expert.act(seen, cats, env.position[:, 1] - env.start_position[:, 1])
        obs, _, done, _ = env.step(act)
        ended |= done
        arrived[~ended & (arrived < 0) & (np.abs(env.position[:, 1] - targets) < 0.05)] = t + 1
        if ((arrived >= 0) | ended).all():
            break
    return arrived


def test_stairs_style_goes_down_and_up_a_flight():
    """Two-storey v2 houses, starts 0.8 m before either end of the flight and facing it (or
    15 degrees off), a goal it never sees: the `stairs` style reaches the other storey's floor
    within 150 steps every time, down and up. The grid style, whose level camera never sees
    a tread below it and which walks down blind on guessed heights, gets down in at most half
    of these descents (measured: 2 of 6; on 290 cross-storey v2 episodes it succeeds in 0.50
    of those that start upstairs, the stairs style in 0.98)."""
    houses, eps, targets, goals = [], [], [], {}
    for seed in (1, 5, 11):
        house = generate_house("M", seed, version=2)
        ds, _ = dataset_from_houses([house], 1)
        goals.update(ds.goals_by_category)
        bottom, top = flight_ends(house)
        for end, other, storey in ((top, bottom, 1), (bottom, top, 0)):
            away = (end - other) / np.linalg.norm(end - other)
            x, z = end + 0.8 * away
            for offset in (0.0, -15.0):
                yaw = math.atan2(away[0], away[1]) + math.radians(offset)  # facing -away
                start = np.array([x, house.floor_height(storey), z])
                eps.append(
                    dataclasses.replace(
                        ds.episodes[0],
                        episode_id=str(len(eps)),
                        start_position=start,
                        start_yaw=yaw,
                    )
                )
                targets.append(house.floor_height(1 - storey))
        houses.append(house)
    dataset, targets = EpisodeDataset(eps, goals), np.array(targets)
    down = np.arange(len(eps)) % 4 < 2  # per house: two starts upstairs, two downstairs
    arrived = stair_runs("stairs", dataset, houses, targets, 150)
    assert (arrived > 0).all(), f"steps to the other floor (-1: not within 150): {arrived}"
    grid = stair_runs("grid", dataset, houses, targets, 150)
    assert (grid[down] > 0).sum() <= down.sum() // 2, f"grid got down: {grid[down]}"
