"""The batched ObjectNav environment over the embedded simulator.

`step(actions[N]) -> (obs, reward[N], done[N], info)` moves every agent, renders every view
in one call, computes Habitat's sensors and measures (REFERENCE.md) and resets finished
environments to their next episode in the same step (the returned observation is then the
new episode's first). `info` holds per-env arrays; the episode-end metrics are valid where
`done` is true.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

from pirlnav.config import EnvConfig
from pirlnav.sim.agent import (
    STOP,
    build_nav_bank,
    elevation_sensor,
    geodesic_distance,
    pose_sensors,
    step_agents,
)
from pirlnav.sim.categories import CATEGORIES, GOAL_CATEGORIES
from pirlnav.sim.house import House
from pirlnav.sim.kernels import normalise_depth_inplace
from pirlnav.sim.navmesh import build_navgrid
from pirlnav.sim.render import Renderer
from pirlnav.sim.world import build_world_bank
from pirlnav.task import metrics
from pirlnav.task.dataset import DatasetError, EpisodeDataset, goal_key
from pirlnav.task.episodes import goal_field, parse_scene, scene_name

NUM_ACTIONS = 6


def load_houses(dataset: EpisodeDataset, cache_dir: str | os.PathLike) -> list[House]:
    """The houses a dataset's scenes name, generated into (or read from) a cache folder."""
    from pirlnav.sim.generate import load_or_generate

    houses = []
    for scene in dataset.scenes:
        preset, seed, version = parse_scene(scene)
        houses.append(load_or_generate(cache_dir, preset, seed, version=version))
    return houses


class EpisodeQueue:
    """The order environments take episodes in: a seeded permutation of all of them (or
    dataset order without `shuffle`), drawn anew when it runs out. ObjectNavEnv takes one per
    env that starts an episode, in env order; the BC frame cache's replayer takes them the same
    way without an env, so the two play the same demos in the same envs."""

    def __init__(self, num_episodes: int, seed: int | None, shuffle: bool = True):
        self.num_episodes = num_episodes
        self.shuffle = shuffle
        self.rng = np.random.default_rng(seed)
        self.queue: list[int] = []

    def next(self) -> int:
        """The next episode's index."""
        if not self.queue:
            n = self.num_episodes
            order = self.rng.permutation(n) if self.shuffle else np.arange(n)
            self.queue = list(order[::-1])
        return int(self.queue.pop())

    def restart(self, seed: int | None = None) -> None:
        """Draw a new order at the next episode (from a new generator when `seed` is given)."""
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        self.queue = []

    def state_dict(self) -> dict:
        """What is left of the order, and the generator (the keys ObjectNavEnv's state uses)."""
        return {"queue": np.array(self.queue, np.int64), "rng": self.rng.bit_generator.state}

    def load_state_dict(self, state: dict) -> None:
        """Continue from a state_dict (or an ObjectNavEnv's, which holds the same keys)."""
        self.queue = [int(i) for i in state["queue"]]
        self.rng.bit_generator.state = state["rng"]


@dataclass
class EpisodeTable:
    """The episodes of a dataset as arrays, resolved against the env's houses and fields."""

    house: np.ndarray
    start_position: np.ndarray
    start_yaw: np.ndarray
    goal: np.ndarray
    field_offset: np.ndarray
    d0: np.ndarray


class ObjectNavEnv:
    """N ObjectNav environments over a bank of houses, stepped together."""

    def __init__(
        self,
        dataset: EpisodeDataset,
        houses: list[House],
        config: EnvConfig | None = None,
        shuffle: bool = True,
    ):
        self.config = config or EnvConfig()
        self.dataset = dataset
        if not dataset.episodes:
            raise DatasetError("episode dataset is empty")
        sim = self.config.sim
        by_name = {h.name: h for h in houses}
        scene_names = [scene_name(s) for s in dataset.scenes]
        missing = [s for s in scene_names if s not in by_name]
        if missing:
            raise DatasetError(f"no house given for scenes {', '.join(missing[:3])}")
        self.houses = [by_name[s] for s in scene_names]
        self.navs = [
            build_navgrid(h, sim.agent_radius, sim.agent_height, sim.max_climb) for h in self.houses
        ]
        self.world = build_world_bank(self.houses)
        self.nav_bank = build_nav_bank(self.navs)
        self.renderer = Renderer(self.world, sim.height, sim.width, sim.hfov)
        self.episodes = self._episode_table(scene_names)
        self.instance_category = [h.instance_category for h in self.houses]
        # The same tables end to end (house h's at category_offset[h]), for batched kernels.
        self.category_offset = np.cumsum([0] + [len(t) for t in self.instance_category])
        self.category_table = np.concatenate(self.instance_category).astype(np.int32)
        self._queue = EpisodeQueue(len(dataset.episodes), self.config.seed, shuffle)
        n = self.num_envs = int(self.config.num_envs)
        if n < 1:
            raise ValueError(f"num_envs must be at least 1, got {n}")
        self.house = np.zeros(n, np.int64)
        self.position = np.zeros((n, 3))
        self.yaw = np.zeros(n)
        self.pitch = np.zeros(n)
        self.episode_index = np.zeros(n, np.int64)
        self.start_position = np.zeros((n, 3))
        self.start_yaw = np.zeros(n)
        self.goal = np.zeros(n, np.int64)
        self.field_offset = np.zeros(n, np.int64)
        self.steps = np.zeros(n, np.int64)
        self.path_length = np.zeros(n)
        self.collisions = np.zeros(n, np.int64)
        self.distance = np.zeros(n)

    def _episode_table(self, scene_names: list[str]) -> EpisodeTable:
        index = {name: k for k, name in enumerate(scene_names)}
        fields, offsets, total = [], {}, 0
        eps = self.dataset.episodes
        house = np.array([index[scene_name(e.scene_id)] for e in eps], np.int64)
        field_offset = np.zeros(len(eps), np.int64)
        for i, ep in enumerate(eps):
            key = goal_key(ep.scene_id, ep.object_category)
            if key not in offsets:
                fld = goal_field(self.navs[house[i]], self.dataset.goals_of(ep))
                offsets[key] = total
                fields.append(fld)
                total += len(fld)
            field_offset[i] = offsets[key]
        self.fields = np.concatenate(fields).astype(np.float32)
        start = np.array([e.start_position for e in eps], np.float64)
        d0 = geodesic_distance(self.nav_bank, house, start, self.fields, field_offset)
        bad = np.flatnonzero(~np.isfinite(d0))
        if len(bad):
            e = eps[bad[0]]
            raise DatasetError(
                f"episode {e.episode_id} in {e.scene_id}: start is off the navigable area or "
                f"its goal is unreachable ({len(bad)} such episodes)"
            )
        goal = np.array([GOAL_CATEGORIES.index(e.object_category) for e in eps], np.int64)
        yaw = np.array([e.start_yaw for e in eps], np.float64)
        return EpisodeTable(house, start, yaw, goal, field_offset, d0)

    # -- episodes -------------------------------------------------------------------------

    def _start(self, envs: np.ndarray) -> None:
        t = self.episodes
        for e in envs:
            i = self._queue.next()
            self.episode_index[e] = i
            self.house[e] = t.house[i]
        idx = self.episode_index[envs]
        self.start_position[envs] = t.start_position[idx]
        self.start_yaw[envs] = t.start_yaw[idx]
        self.goal[envs] = t.goal[idx]
        self.field_offset[envs] = t.field_offset[idx]
        self.position[envs] = t.start_position[idx]
        self.yaw[envs] = t.start_yaw[idx]
        self.pitch[envs] = 0.0
        self.steps[envs] = 0
        self.path_length[envs] = 0.0
        self.collisions[envs] = 0
        self.distance[envs] = t.d0[idx]

    def reset(self, seed: int | None = None) -> dict[str, np.ndarray]:
        """Start every environment on a new episode; returns the first observations."""
        self._queue.restart(seed)
        self._start(np.arange(self.num_envs))
        return self.observe()

    _STATE = (
        "house",
        "position",
        "yaw",
        "pitch",
        "episode_index",
        "start_position",
        "start_yaw",
        "goal",
        "field_offset",
        "steps",
        "path_length",
        "collisions",
        "distance",
    )

    def state_dict(self) -> dict:
        """Everything that moves: per-env state, the episode queue and its generator (resume)."""
        state = {k: getattr(self, k).copy() for k in self._STATE}
        return {**state, **self._queue.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        """Restore what state_dict saved (same dataset, houses and num_envs)."""
        for k in self._STATE:
            value = np.asarray(state[k])
            if value.shape != getattr(self, k).shape:
                raise ValueError(
                    f"env state {k} has shape {value.shape}, expected {getattr(self, k).shape}"
                )
            setattr(self, k, value.copy())
        self._queue.load_state_dict(state)

    # -- sensors --------------------------------------------------------------------------

    def observe(self) -> dict[str, np.ndarray]:
        """Habitat's ObjectNav sensors for the current poses (and semantic instance ids)."""
        sim = self.config.sim
        cam = self.position + np.array([0.0, sim.camera_height, 0.0])
        out = self.renderer.render(self.house, cam, self.yaw, self.pitch)
        if sim.normalize_depth:  # in place: the arrays are fresh every step
            normalise_depth_inplace(out["depth"], sim.depth_min, sim.depth_max)
        gps, compass = pose_sensors(self.position, self.yaw, self.start_position, self.start_yaw)
        return {
            "rgb": out["rgb"],
            "depth": out["depth"][..., None],
            "semantic": out["instance"],
            "gps": gps,
            "compass": compass,
            "elevation": elevation_sensor(self.position, self.start_position),
            "objectgoal": self.goal[:, None].copy(),
        }

    def semantic_category(self, semantic: np.ndarray) -> np.ndarray:
        """Category ids (sim.categories.CATEGORIES, -1 for none) of a batch of instance images."""
        out = np.empty(semantic.shape, np.int32)
        for e in range(len(semantic)):
            table = self.instance_category[self.house[e]]
            out[e] = table[semantic[e]]
        return out

    # -- stepping -------------------------------------------------------------------------

    def step(
        self, actions: np.ndarray, observe: bool = True
    ) -> tuple[dict | None, np.ndarray, np.ndarray, dict]:
        """Advance every env one action; finished ones restart (see the module docstring).

        `observe=False` skips rendering and sensors (obs is None), for experts that need none.
        """
        task = self.config.task
        actions = np.asarray(actions, np.int64).reshape(-1)
        if actions.shape != (self.num_envs,):
            raise ValueError(f"expected {self.num_envs} actions, got shape {actions.shape}")
        if actions.min(initial=0) < 0 or actions.max(initial=0) >= NUM_ACTIONS:
            raise ValueError(f"actions must be in 0..{NUM_ACTIONS - 1}")
        sim = self.config.sim
        collided, moved = step_agents(
            self.nav_bank,
            actions,
            self.house,
            self.position,
            self.yaw,
            self.pitch,
            sim.forward_step,
            math.radians(sim.turn_angle),
            math.radians(sim.tilt_angle),
        )
        self.steps += 1
        self.path_length += moved
        self.collisions += collided
        t = self.episodes
        idx = self.episode_index
        dist = geodesic_distance(
            self.nav_bank, self.house, self.position, self.fields, self.field_offset
        )
        stop = actions == STOP
        succeeded = metrics.success(stop, dist, task.success_distance)
        progress = np.where(np.isfinite(dist), self.distance - dist, 0.0)
        reward = task.success_reward * succeeded + task.slack_reward
        reward = reward + task.distance_reward_scale * progress
        self.distance = dist
        truncated = ~stop & (self.steps >= task.max_episode_steps)
        done = stop | truncated
        d0 = t.d0[idx]
        info = {
            "episode_index": idx.copy(),
            "success": succeeded,
            "spl": metrics.spl(succeeded, d0, self.path_length),
            "soft_spl": metrics.soft_spl(dist, d0, self.path_length),
            "distance_to_goal": dist.copy(),  # self.distance is reset in place below
            "num_steps": self.steps.copy(),
            "path_length": self.path_length.copy(),
            "collisions": self.collisions.copy(),
            "collided": collided,
            "truncated": truncated,
            "position": self.position.copy(),  # the pose after the action, before any reset
            "yaw": self.yaw.copy(),
        }
        if done.any():
            self._start(np.flatnonzero(done))
        obs = self.observe() if observe else None
        return obs, reward.astype(np.float32), done, info

    def category_name(self, goal: int) -> str:
        """Goal category name of an `objectgoal` id."""
        return CATEGORIES[goal]
