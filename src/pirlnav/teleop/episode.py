"""One human-driven episode: a one-env ObjectNavEnv, its frames as PNG, and the practice map.

The env is the same batched env that experts and replay use (same body, motion and success),
so a recorded action sequence replays to the same poses (experts/replay.py).
"""

from __future__ import annotations

import base64
import io

import numpy as np

from pirlnav.config import EnvConfig, SimConfig
from pirlnav.sim.house import House
from pirlnav.task.dataset import EpisodeDataset, goal_key
from pirlnav.task.env import ObjectNavEnv
from pirlnav.task.episodes import Episode


def png_data_url(rgb: np.ndarray) -> str:
    """An RGB uint8 image as a `data:image/png;base64,...` URL (lossless, for scripts too)."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(rgb)).save(buf, "PNG", compress_level=1)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode()


class TeleopEpisode:
    """A single episode stepped one action at a time (see the module docstring)."""

    def __init__(self, episode: Episode, goals: list, house: House, resolution: int):
        key = goal_key(episode.scene_id, episode.object_category)
        dataset = EpisodeDataset([episode], {key: goals})
        sim = SimConfig(height=resolution, width=resolution)
        self.episode, self.goals, self.house = episode, goals, house
        self.env = ObjectNavEnv(dataset, [house], EnvConfig(sim=sim, num_envs=1), shuffle=False)
        self.obs = self.env.reset()
        self.steps = 0
        self.done = False
        self.success = False
        self.max_steps = self.env.config.task.max_episode_steps

    def frame(self) -> str:
        """The current egocentric view as a PNG data URL."""
        return png_data_url(self.obs["rgb"][0])

    def step(self, action: int) -> dict:
        """Take an action; the pose after it, and whether (and how) the episode ended."""
        if self.done:
            raise RuntimeError("the episode has ended")
        obs, _, done, info = self.env.step(np.array([action]), observe=True)
        self.steps += 1
        self.done, self.success = bool(done[0]), bool(info["success"][0])
        if not self.done:  # a finished env has moved on to its next episode: keep the last view
            self.obs = obs
        return {
            "position": [float(v) for v in info["position"][0]],
            "yaw": float(info["yaw"][0]),
            "done": self.done,
            "success": self.success,
            "spl": float(info["spl"][0]),
            "collided": bool(info["collided"][0]),
        }

    @property
    def position(self) -> list[float]:
        """The agent's position now (the last pose once the episode has ended)."""
        return [float(v) for v in self.env.position[0]]

    def practice_map(self) -> dict:
        """Top-down maps of every storey (goal instances outlined in red) and their extents,
        for `--practice`: the page draws the path on them."""
        from pirlnav.sim.topdown import draw_box, storey_map

        house, vs = self.house, self.house.voxel_size
        maps = []
        for storey in range(house.num_storeys):
            img, (x0, x1, z1, z0) = storey_map(house, self.env.navs[0], storey)
            rgb = (np.clip(img, 0, 1) * 255).astype(np.uint8)
            for g in self.goals:
                b = house.instance_bbox[g.object_id]
                if house.storey_at(b[1]) != storey:
                    continue
                c0, c1 = int((b[0] - x0) / vs), int(np.ceil((b[3] - x0) / vs))
                r0, r1 = int((b[2] - z0) / vs), int(np.ceil((b[5] - z0) / vs))
                c0, r0 = max(c0 - 1, 0), max(r0 - 1, 0)
                c1, r1 = min(c1 + 1, rgb.shape[1] - 1), min(r1 + 1, rgb.shape[0] - 1)
                draw_box(rgb, r0, c0, r1, c1, (230, 30, 30))
            maps.append(
                {
                    "image": png_data_url(rgb),
                    "extent": [x0, x1, z0, z1],
                    "floor_y": float(house.floor_height(storey)),
                }
            )
        return {"storeys": maps, "storey": int(house.storey_at(self.episode.start_position[1]))}

    def storey(self) -> int:
        """The storey the agent stands on."""
        return int(self.house.storey_at(self.env.position[0, 1]))
