"""Episode videos: the egocentric view beside a top-down map with the path so far.

Frames are composed with NumPy (no plotting per frame) and written as GIF through imageio,
or MP4 when imageio's ffmpeg plugin is installed and the path ends in .mp4.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from pirlnav.atomic import atomic_path
from pirlnav.sim.house import House
from pirlnav.sim.navmesh import NavGrid
from pirlnav.sim.topdown import storey_map

PANEL = 256


def _resize_nearest(img: np.ndarray, size: int) -> tuple[np.ndarray, float]:
    """Nearest-neighbour resize of (H, W, 3) so the longer side is `size`; returns the scale."""
    h, w = img.shape[:2]
    scale = size / max(h, w)
    rows = np.minimum((np.arange(round(h * scale)) / scale).astype(int), h - 1)
    cols = np.minimum((np.arange(round(w * scale)) / scale).astype(int), w - 1)
    return img[rows][:, cols], scale


def _pad(img: np.ndarray, height: int) -> np.ndarray:
    """White padding below to `height` rows and a 4-pixel gutter on the right."""
    return np.pad(img, ((0, height - img.shape[0]), (0, 4), (0, 0)), constant_values=255)


class EpisodeFilm:
    """Accumulates the frames of one episode in one house."""

    def __init__(self, house: House, nav: NavGrid, title: str = ""):
        self.house, self.nav, self.title = house, nav, title
        self.maps: dict[int, tuple[np.ndarray, float]] = {}
        self.frames: list[np.ndarray] = []
        self.path: list[np.ndarray] = []

    def _map(self, storey: int) -> tuple[np.ndarray, float]:
        if storey not in self.maps:
            img, _ = storey_map(self.house, self.nav, storey)
            self.maps[storey] = _resize_nearest((img * 255).astype(np.uint8), PANEL)
        return self.maps[storey]

    def add(self, rgb: np.ndarray, position: np.ndarray, yaw: float) -> None:
        """One step: the egocentric RGB (H, W, 3) and the agent's pose."""
        self.path.append(np.asarray(position, np.float64))
        storey = self.house.storey_at(float(position[1]))
        base, scale = self._map(storey)
        frame_map = base.copy()
        vs = self.house.voxel_size

        def to_px(p):  # map image: rows along +z, columns along +x
            o = self.house.origin
            return ((p[2] - o[2]) / vs * scale, (p[0] - o[0]) / vs * scale)

        pts = np.array([to_px(p) for p in self.path])
        if len(pts) > 1:  # the path so far, as densely sampled segments
            seg = np.concatenate([np.linspace(a, b, 12) for a, b in zip(pts[:-1], pts[1:])])
            r = np.clip(seg[:, 0].astype(int), 0, frame_map.shape[0] - 1)
            c = np.clip(seg[:, 1].astype(int), 0, frame_map.shape[1] - 1)
            frame_map[r, c] = (40, 90, 230)
        r0, c0 = pts[-1]
        for t in np.linspace(0, 6, 13):  # heading tick: forward is (-sin, -cos) in (x, z)
            rr = int(r0 - t * np.cos(yaw))
            cc = int(c0 - t * np.sin(yaw))
            if 0 <= rr < frame_map.shape[0] and 0 <= cc < frame_map.shape[1]:
                frame_map[rr, cc] = (230, 40, 40)
        rr, cc = np.ogrid[: frame_map.shape[0], : frame_map.shape[1]]
        frame_map[(rr - r0) ** 2 + (cc - c0) ** 2 <= 9] = (230, 40, 40)
        ego, _ = _resize_nearest(np.asarray(rgb, np.uint8), PANEL)
        h = max(ego.shape[0], frame_map.shape[0])
        self.frames.append(np.concatenate([_pad(ego, h), _pad(frame_map, h)], axis=1))

    def write(self, path: str | os.PathLike, fps: int = 8) -> Path:
        """Write the frames as GIF (or MP4), atomically."""
        import imageio.v3 as iio

        path = Path(path)
        with atomic_path(path) as tmp:
            if path.suffix == ".mp4":
                iio.imwrite(tmp, np.stack(self.frames), fps=fps)
            else:
                iio.imwrite(tmp, np.stack(self.frames), duration=1000 / fps, loop=0)
        return path
