"""The batched ObjectNav env as a Gymnasium `VectorEnv` (same-step autoreset)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode

from pirlnav.sim.categories import GOAL_CATEGORIES
from pirlnav.task.env import NUM_ACTIONS, ObjectNavEnv

_METRICS = ("success", "spl", "soft_spl", "distance_to_goal", "num_steps", "path_length")


class ObjectNavVectorEnv(gym.vector.VectorEnv):
    """Gymnasium view of an ObjectNavEnv: terminated = STOP called, truncated = step limit.

    Finished environments restart within the same step (`AutoresetMode.SAME_STEP`); their
    episode metrics are in `infos["final_info"]` (arrays, masked by `infos["_final_info"]`).
    """

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(self, env: ObjectNavEnv):
        self.env = env
        self.num_envs = env.num_envs
        sim = env.config.sim
        h, w = sim.height, sim.width
        self.single_observation_space = gym.spaces.Dict(
            {
                "rgb": gym.spaces.Box(0, 255, (h, w, 3), np.uint8),
                "depth": gym.spaces.Box(0.0, np.inf, (h, w, 1), np.float32),
                "semantic": gym.spaces.Box(0, np.iinfo(np.int32).max, (h, w), np.int32),
                "gps": gym.spaces.Box(-np.inf, np.inf, (2,), np.float32),
                "compass": gym.spaces.Box(-np.pi, np.pi, (1,), np.float32),
                "elevation": gym.spaces.Box(-np.inf, np.inf, (1,), np.float32),
                "objectgoal": gym.spaces.Box(0, len(GOAL_CATEGORIES) - 1, (1,), np.int64),
            }
        )
        self.single_action_space = gym.spaces.Discrete(NUM_ACTIONS)
        self.observation_space = gym.vector.utils.batch_space(
            self.single_observation_space, self.num_envs
        )
        self.action_space = gym.spaces.MultiDiscrete([NUM_ACTIONS] * self.num_envs)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start every environment on a new episode."""
        return self.env.reset(seed=seed), {}

    def step(self, actions):
        """One action per environment; see the class docstring for the autoreset."""
        obs, reward, done, info = self.env.step(np.asarray(actions))
        truncated = info["truncated"]
        terminated = done & ~truncated
        infos = {}
        if done.any():
            infos["final_info"] = {k: info[k] for k in _METRICS}
            infos["_final_info"] = done.copy()
        return obs, reward.astype(np.float64), terminated, truncated, infos
