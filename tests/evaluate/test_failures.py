"""Failure modes of hand-built episodes in a hand-made house, one per mode, run through the real
evaluator with scripted actions; precedence; trajectory recording against a direct count."""

import dataclasses
import math

import numpy as np
import pytest

from pirlnav.config import EnvConfig, SimConfig, TaskConfig
from pirlnav.evaluate.evaluator import evaluate_with_trajectories
from pirlnav.evaluate.failures import (
    MODES,
    FailureConfig,
    label_episode,
    label_failures,
    summarise_failures,
)
from pirlnav.evaluate.run import pick_videos
from pirlnav.evaluate.trajectory import FORMAT_VERSION, Trajectories
from pirlnav.sim.agent import LOOK_DOWN, MOVE_FORWARD, STOP, TURN_LEFT
from pirlnav.sim.handmade import handmade_house
from pirlnav.sim.navmesh import build_navgrid
from pirlnav.sim.world import build_world_bank
from pirlnav.task.dataset import EpisodeDataset, goal_key
from pirlnav.task.episodes import Episode, find_goals, scene_id

F, L = MOVE_FORWARD, TURN_LEFT
MAX_STEPS = 60
# A 4 m x 12 m hall (z from -6 to 6; yaw 0 faces -z): the sofa (the goal) against the -z wall,
# an armchair (a similar distractor) near the +z end.
HALL = [
    ("sofa", -1.0, 0.0, -6.0, 1.0, 0.8, -5.2),
    ("armchair", 1.0, 0.0, 4.6, 1.9, 0.9, 5.5),
]
AROUND = [L] * 6  # half a turn


def square(n):  # 1 m squares, turning left: most moves re-enter visited cells
    return ([F] * 4 + [L] * 3) * n


# (expected mode, start x, z, yaw, actions); every episode looks for the sofa.
EPISODES = [
    ("recognition", 0.0, -2.5, 0.0, AROUND + [F] * 4 + [STOP]),  # sees it, walks away
    ("early_stop", 0.0, 1.0, math.pi, [STOP]),  # faces the far wall, stops at once
    ("last_mile", 0.0, -3.0, 0.0, [F] * 12 + AROUND + [F] * 6 + [STOP]),  # bumps, leaves
    ("semantic_confusion", 0.8, 3.9, math.pi, [LOOK_DOWN, STOP]),  # stops at the armchair
    ("looping", -0.5, 2.0, math.pi, square(MAX_STEPS)),  # far from the sofa: never "in view"
    ("exploration", 0.0, 1.5, math.pi, [L] * MAX_STEPS),  # turns on the spot till the limit
    (None, 0.0, 0.0, 0.0, None),  # starts on a view point and stops: success
]


class ScriptedAgent:
    """Plays a fixed action list per episode (STOP after it)."""

    def __init__(self, scripts):
        self.scripts = scripts

    def reset(self, envs):
        """Nothing to forget."""

    def act(self, obs, env):
        """The script's action at each env's step."""
        out = np.full(env.num_envs, STOP)
        for e in range(env.num_envs):
            s, t = self.scripts[int(env.episode_index[e])], int(env.steps[e])
            out[e] = s[t] if t < len(s) else STOP
        return out


@pytest.fixture(scope="module")
def hall():
    return handmade_house(4.0, 12.0, HALL)


@pytest.fixture(scope="module")
def recorded(hall):
    nav = build_navgrid(hall)
    sim, task = SimConfig(), TaskConfig(max_episode_steps=MAX_STEPS)
    goals = find_goals(hall, nav, build_world_bank([hall]), 0, sim, task)
    vp = goals["sofa"][0].view_points
    eps, scripts = [], []
    for k, (_, x, z, yaw, actions) in enumerate(EPISODES):
        start = np.array([x, 0.0, z]) if actions is not None else vp[np.argmax(vp[:, 2])]
        eps.append(Episode(str(k), scene_id(hall), start, yaw, "sofa", 0.0))
        scripts.append(actions if actions is not None else [STOP])
    ds = EpisodeDataset(eps, {goal_key(eps[0].scene_id, "sofa"): goals["sofa"]})
    results, arrays = evaluate_with_trajectories(
        ScriptedAgent(scripts), ds, [hall], EnvConfig(sim, task, num_envs=3)
    )
    traj = Trajectories({**arrays, "format_version": np.asarray(FORMAT_VERSION)})
    return results, traj, goals


def with_arrays(traj, **changes):
    """A copy of a trajectory file with some arrays replaced."""
    return Trajectories({**traj.arrays, **{k: np.asarray(v) for k, v in changes.items()}})


def test_each_hand_built_episode_lands_in_its_mode(recorded):
    results, traj, _ = recorded
    got = {i: label_episode(traj, i) for i in range(traj.num_episodes)}
    for i, (mode, *_rest) in enumerate(EPISODES):
        assert (got[i].mode if got[i] else None) == mode, (i, got[i])
    assert results[-1].success == 1.0 and all(r.success == 0.0 for r in results[:-1])
    assert "repeated_collisions_near_goal" in got[2].flags  # it bumped into the sofa
    assert "step_limit" in got[5].flags and "goal_seen" in got[0].flags


def test_precedence_when_several_modes_apply(recorded):
    _, traj, _ = recorded
    confusion = label_episode(traj, 3)
    assert confusion.mode == "semantic_confusion" and "early_stop" in confusion.flags
    # The early stop with the goal moved to another floor the agent never reached: inter-floor
    # comes first, early stop stays a flag.
    moved = with_arrays(traj, goal_floor=np.where(np.arange(traj.num_episodes) == 1, 1, 0))
    lab = label_episode(moved, 1)
    assert lab.mode == "inter_floor" and "early_stop" in lab.flags
    # ... unless the agent did set foot on that floor.
    floor = traj["floor"].copy()
    floor[traj.rows(1)] = 1
    assert label_episode(with_arrays(moved, floor=floor), 1).mode == "early_stop"
    # A stricter view threshold hides the sofa: recognition gives way to early stop.
    strict = FailureConfig(min_view_share=1.0)
    assert label_episode(traj, 0, strict).mode == "early_stop"
    assert MODES.index("last_mile") < MODES.index("recognition")


def test_successes_never_labelled_and_counts_sum(recorded):
    _, traj, _ = recorded
    assert label_episode(traj, len(EPISODES) - 1) is None
    labels = label_failures(traj)
    body = summarise_failures(traj, labels)
    assert body["episodes"] == len(EPISODES) and body["failed"] == len(EPISODES) - 1
    assert sum(m["count"] for m in body["modes"].values()) == body["failed"]
    assert str(len(EPISODES) - 1) not in [e["episode_id"] for e in body["per_episode"]]
    assert set(body["per_episode"][0]) == {"scene_id", "episode_id", "mode", "flags"}
    # examples name episodes by scene and id (habitat numbers episodes per content file)
    first = body["per_episode"][0]
    assert f"{first['scene_id']}/{first['episode_id']}" in body["modes"][first["mode"]]["examples"]
    # A success with every failure test true is still not labelled.
    assert label_episode(with_arrays(traj, success=np.ones(traj.num_episodes)), 1) is None


def test_trajectory_rows_and_views_match_a_direct_count(recorded, hall):
    results, traj, goals = recorded
    for i, r in enumerate(results):
        rows = traj.rows(i)
        assert rows.stop - rows.start == r.num_steps + 1
        script = EPISODES[i][4] or [STOP]
        assert traj["action"][rows][-1] == -1 and traj["action"][rows][0] == script[0]
        assert traj["distance"][rows][-1] == pytest.approx(r.distance_to_goal, abs=1e-4)
    # The recognition episode's first view, rendered again and counted pixel by pixel.
    from pirlnav.sim.render import Renderer

    v = traj.views(0)
    sim = SimConfig()
    rend = Renderer(build_world_bank([hall]), sim.height, sim.width, sim.hfov)
    p = traj["position"][traj.rows(0)][:1].astype(np.float64) + [0, sim.camera_height, 0]
    inst = rend.render(np.zeros(1, np.int64), p, np.zeros(1), np.zeros(1))["instance"][0]
    sofa = goals["sofa"][0].object_id
    first = (v["row"] == 0) & (v["instance"] == sofa)
    assert first.sum() == 1 and v["pixels"][first][0] == np.sum(inst == sofa) > 0
    assert 2.0 < v["distance"][first][0] < 3.0  # mean depth of the sofa's pixels, metres
    assert not np.any(np.isin(v["category"], [16, 17, 18]))  # walls, floor, ceiling left out
    assert np.all(traj["floor"] == 0) and np.all(traj["goal_floor"] == 0)
    assert traj["collided"][traj.rows(2)].sum() >= 3


def test_pick_videos_mixes_successes_and_modes(recorded):
    _, traj, _ = recorded
    labels = label_failures(traj)
    picked = pick_videos(traj["success"], labels, 4)
    assert len(picked) == 4 and len(EPISODES) - 1 in picked
    modes = {lab.mode for lab in labels if lab.index in picked}
    assert len(modes) == 3
    assert pick_videos(np.zeros(3), [], 5) == []
    with pytest.raises(dataclasses.FrozenInstanceError):
        FailureConfig().min_view_share = 0.0


def test_the_goal_storey_breakdown_splits_the_episodes_that_need_the_stairs():
    from pirlnav.evaluate.failures import EpisodeLabel
    from pirlnav.evaluate.failures_report import breakdowns

    # four episodes in two-storey houses: two start on the goal's storey (one solved), two
    # below it (none solved: one never climbed, one climbed and stopped at a look-alike)
    arrays = {
        "success": np.array([1, 0, 0, 0], np.float32),
        "goal_category": np.zeros(4, np.int16),
        "d0": np.full(4, 3.0, np.float32),
        "num_floors": np.full(4, 2, np.int16),
        "start_floor": np.array([0, 1, 0, 0], np.int16),
        "goal_floor": np.array([0, 1, 1, 1], np.int16),
    }
    labels = [
        EpisodeLabel(1, "1", "early_stop"),
        EpisodeLabel(2, "2", "inter_floor"),
        EpisodeLabel(3, "3", "semantic_confusion"),
    ]
    rows = breakdowns(Trajectories(arrays), labels)["goal_storey"]
    same, other = rows["on the start's storey"], rows["on another storey"]
    assert (same["episodes"], same["success"], same["failed"]) == (2, 0.5, 1)
    assert (other["episodes"], other["success"], other["failed"]) == (2, 0.0, 2)
    assert other["modes"]["inter_floor"] == 1 and other["modes"]["semantic_confusion"] == 1
    assert same["modes"]["early_stop"] == 1 and same["modes"]["inter_floor"] == 0
