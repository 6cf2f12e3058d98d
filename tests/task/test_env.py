"""The batched env: sensors' frames and signs, measures, reward, limits, autoreset, Gymnasium."""

import math

import numpy as np
import pytest

from pirlnav.config import EnvConfig, TaskConfig
from pirlnav.sim.agent import LOOK_UP, MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT
from pirlnav.sim.categories import GOAL_CATEGORIES
from pirlnav.task.dataset import DatasetError, EpisodeDataset
from pirlnav.task.env import ObjectNavEnv
from pirlnav.task.episodes import Episode
from pirlnav.task.vector_env import ObjectNavVectorEnv


def one_episode(room_dataset, **changes):
    ep = room_dataset.episodes[0]
    fields = {**ep.__dict__, **changes}
    return EpisodeDataset([Episode(**fields)], room_dataset.goals_by_category)


def make_env(room, dataset, n=1, **task):
    return ObjectNavEnv(
        dataset, [room], EnvConfig(num_envs=n, task=TaskConfig(**task)), shuffle=False
    )


def test_gps_and_compass_signs(room, room_dataset):
    # Start at the room centre facing yaw 0.4 rad.
    ds = one_episode(room_dataset, start_position=np.array([0.0, 0.0, 1.0]), start_yaw=0.4)
    env = make_env(room, ds)
    obs = env.reset()
    assert np.allclose(obs["gps"], 0.0) and np.allclose(obs["compass"], 0.0)
    obs, *_ = env.step([MOVE_FORWARD])
    assert obs["gps"][0] == pytest.approx([0.25, 0.0], abs=1e-5)  # [forward, right]
    obs, *_ = env.step([TURN_LEFT])
    assert obs["compass"][0, 0] == pytest.approx(math.radians(30), abs=1e-5)  # left: larger
    for _ in range(4):
        obs, *_ = env.step([TURN_RIGHT])
    assert obs["compass"][0, 0] == pytest.approx(-math.radians(90), abs=1e-5)
    obs, *_ = env.step([MOVE_FORWARD])  # facing the start frame's right
    assert obs["gps"][0] == pytest.approx([0.25, 0.25], abs=1e-5)
    assert obs["objectgoal"][0, 0] == GOAL_CATEGORIES.index(ds.episodes[0].object_category)


def test_elevation_is_the_height_above_the_start(room, room_dataset):
    env = make_env(room, room_dataset, n=2)
    obs = env.reset()
    assert obs["elevation"].shape == (2, 1) and obs["elevation"].dtype == np.float32
    assert np.all(obs["elevation"] == 0.0)
    obs, *_ = env.step([MOVE_FORWARD, TURN_LEFT])
    assert np.all(obs["elevation"] == 0.0)  # one floor: walking keeps the height
    env.position[1, 1] += 2.9  # as on the next storey up
    obs = env.observe()
    assert obs["elevation"][:, 0] == pytest.approx([0.0, 2.9], abs=1e-6)
    assert ObjectNavVectorEnv(env).single_observation_space["elevation"].shape == (1,)


def test_observation_shapes(room, room_dataset):
    env = make_env(room, room_dataset, n=3)
    obs = env.reset()
    assert obs["rgb"].shape == (3, 64, 64, 3) and obs["rgb"].dtype == np.uint8
    assert obs["depth"].shape == (3, 64, 64, 1)
    assert 0.0 <= obs["depth"].min() and obs["depth"].max() <= 1.0
    assert obs["gps"].shape == (3, 2) and obs["compass"].shape == (3, 1)
    obs, *_ = env.step([LOOK_UP, LOOK_UP, MOVE_FORWARD])  # tilted and level in one batch
    assert obs["rgb"].shape == (3, 64, 64, 3)


def goal_walk(env, view_point):
    """Teleport-free check: put the agent on a view point and call STOP."""
    env.position[0] = view_point
    env.distance[0] = 0.0
    return env.step([STOP])


def test_success_spl_and_reward(room, room_dataset):
    ep = room_dataset.episodes[0]
    env = make_env(room, one_episode(room_dataset))
    env.reset()
    goal = room_dataset.goals_of(ep)[0]
    _, reward, done, info = goal_walk(env, goal.view_points[0])
    assert done[0] and info["success"][0] == 1.0 and reward[0] == 1.0
    # It "walked" 0 m (placed by hand), shorter than d0: SPL = 1.
    assert info["spl"][0] == pytest.approx(1.0) and info["soft_spl"][0] == pytest.approx(1.0)
    # Stopping at the start fails and gets no reward; soft SPL is 0 (no progress).
    env.reset()
    _, reward, done, info = env.step([STOP])
    assert done[0] and info["success"][0] == 0.0 and reward[0] == 0.0
    assert info["soft_spl"][0] == pytest.approx(0.0, abs=1e-6)
    assert info["distance_to_goal"][0] == pytest.approx(env.episodes.d0[0], abs=1e-6)


def test_step_limit_and_autoreset(room, room_dataset):
    env = make_env(room, room_dataset, max_episode_steps=5)
    env.reset()
    for i in range(5):
        _, _, done, info = env.step([TURN_LEFT])
    assert done[0] and info["truncated"][0] and info["num_steps"][0] == 5
    assert env.steps[0] == 0 and env.episode_index[0] == 1  # next episode started


def test_shaping_reward(room, room_dataset):
    env = make_env(room, one_episode(room_dataset), distance_reward_scale=1.0, slack_reward=-0.01)
    env.reset()
    before = env.distance[0]
    _, reward, _, info = env.step([MOVE_FORWARD])
    assert reward[0] == pytest.approx(before - info["distance_to_goal"][0] - 0.01, abs=1e-5)


def test_off_navmesh_start_is_a_clear_error(room, room_dataset):
    ds = one_episode(room_dataset, start_position=np.array([0.0, 0.0, -3.0]))  # on the bed
    with pytest.raises(DatasetError, match="off the navigable area"):
        make_env(room, ds)


def test_bad_actions(room, room_dataset):
    env = make_env(room, room_dataset, n=2)
    env.reset()
    with pytest.raises(ValueError, match="actions"):
        env.step([0, 7])
    with pytest.raises(ValueError, match="expected 2 actions"):
        env.step([0])


def test_gymnasium_vector_env(room, room_dataset):
    venv = ObjectNavVectorEnv(make_env(room, room_dataset, n=4, max_episode_steps=3))
    obs, _ = venv.reset(seed=1)
    assert venv.observation_space.contains(obs)
    for _ in range(3):
        obs, _, terminated, truncated, infos = venv.step(np.full(4, TURN_LEFT))
    assert truncated.all() and not terminated.any()
    assert infos["_final_info"].all() and infos["final_info"]["num_steps"].tolist() == [3] * 4


def test_state_dict_round_trip_continues_identically(room, room_dataset):
    a = make_env(room, room_dataset, n=3)
    a.reset(seed=3)
    rng = np.random.default_rng(0)
    acts = rng.integers(0, 4, (40, 3))
    for t in range(20):
        a.step(acts[t])
    b = make_env(room, room_dataset, n=3)
    b.load_state_dict(a.state_dict())
    for t in range(20, 40):
        oa, ra, da, ia = a.step(acts[t])
        ob, rb, db, ib = b.step(acts[t])
        assert np.array_equal(oa["rgb"], ob["rgb"]) and np.array_equal(da, db)
        assert np.array_equal(ia["episode_index"], ib["episode_index"])
