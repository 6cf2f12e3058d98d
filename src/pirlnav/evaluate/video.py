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
from pirlnav.sim.topdown import draw_box, storey_map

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


def _label(frame: np.ndarray, text: str) -> np.ndarray:
    """A red border and a caption on a frame (the decisive event)."""
    from PIL import Image, ImageDraw

    out = frame.copy()
    red = (220, 30, 30)
    out[:4], out[-4:], out[:, :4], out[:, -4:] = red, red, red, red
    img = Image.fromarray(out)
    draw = ImageDraw.Draw(img)
    draw.rectangle([6, 6, 12 + 6 * len(text), 20], fill=(220, 30, 30))
    draw.text((9, 8), text, fill=(255, 255, 255))
    return np.asarray(img)


class EpisodeFilm:
    """Accumulates the frames of one episode in one house."""

    def __init__(
        self, house: House, nav: NavGrid, title: str = "", goals: np.ndarray | None = None
    ):
        self.house, self.nav, self.title = house, nav, title
        self.goals = goals
        """Instance ids outlined in green on the map (the episode's goal objects)."""
        self.maps: dict[int, tuple[np.ndarray, float]] = {}
        self.frames: list[np.ndarray] = []
        self.path: list[np.ndarray] = []
        self.event: tuple[np.ndarray, str] | None = None
        self._trails: dict[int, tuple[np.ndarray, int]] = {}
        """Per storey: the path drawn so far as a mask of map pixels, and the path points it
        covers (each step draws only the new segments: a whole episode stays linear)."""

    def _to_px(self, p: np.ndarray, scale: float) -> tuple[float, float]:
        """Map image (row, column) of a world point: rows along +z, columns along +x."""
        o, vs = self.house.origin, self.house.voxel_size
        return ((p[2] - o[2]) / vs * scale, (p[0] - o[0]) / vs * scale)

    def _map(self, storey: int) -> tuple[np.ndarray, float]:
        if storey not in self.maps:
            img, _ = storey_map(self.house, self.nav, storey)
            base, scale = _resize_nearest((img * 255).astype(np.uint8), PANEL)
            for inst in self.goals if self.goals is not None else ():
                box = self.house.instance_bbox[int(inst)].astype(np.float64)
                if self.house.storey_at(float(box[1])) != storey:
                    continue
                r0, c0 = self._to_px(box[:3], scale)
                r1, c1 = self._to_px(box[3:], scale)
                r0, c0 = max(int(r0) - 2, 0), max(int(c0) - 2, 0)
                r1, c1 = min(int(r1) + 2, base.shape[0] - 1), min(int(c1) + 2, base.shape[1] - 1)
                draw_box(base, r0, c0, r1, c1, (20, 200, 60), width=2)
            self.maps[storey] = base, scale
        return self.maps[storey]

    def add(self, rgb: np.ndarray, position: np.ndarray, yaw: float, event: str = "") -> None:
        """One step: the egocentric RGB (H, W, 3) and the agent's pose; a non-empty `event`
        marks this step (a red border, the label, and a cross on the map from now on)."""
        self.path.append(np.asarray(position, np.float64))
        storey = self.house.storey_at(float(position[1]))
        base, scale = self._map(storey)
        frame_map = base.copy()
        if event:
            self.event = (np.asarray(position, np.float64), event)

        def to_px(p):
            return self._to_px(p, scale)

        trail, drawn = self._trails.get(storey, (np.zeros(base.shape[:2], bool), 1))
        if len(self.path) > drawn:  # the new segments of the path, densely sampled
            pts = np.array([to_px(p) for p in self.path[drawn - 1 :]])
            seg = np.concatenate([np.linspace(a, b, 12) for a, b in zip(pts[:-1], pts[1:])])
            r = np.clip(seg[:, 0].astype(int), 0, frame_map.shape[0] - 1)
            c = np.clip(seg[:, 1].astype(int), 0, frame_map.shape[1] - 1)
            trail[r, c] = True
        self._trails[storey] = trail, len(self.path)
        frame_map[trail] = (40, 90, 230)
        r0, c0 = to_px(self.path[-1])
        for t in np.linspace(0, 6, 13):  # heading tick: forward is (-sin, -cos) in (x, z)
            rr = int(r0 - t * np.cos(yaw))
            cc = int(c0 - t * np.sin(yaw))
            if 0 <= rr < frame_map.shape[0] and 0 <= cc < frame_map.shape[1]:
                frame_map[rr, cc] = (230, 40, 40)
        h, w = frame_map.shape[:2]  # the agent's dot (radius 3), drawn in its own window
        ra, rb = min(max(int(r0) - 4, 0), h), min(max(int(r0) + 5, 0), h)
        ca, cb = min(max(int(c0) - 4, 0), w), min(max(int(c0) + 5, 0), w)
        rr, cc = np.ogrid[ra:rb, ca:cb]
        frame_map[ra:rb, ca:cb][(rr - r0) ** 2 + (cc - c0) ** 2 <= 9] = (230, 40, 40)
        if self.event is not None:  # a cross where the decisive event happened
            er, ec = to_px(self.event[0])
            for t in range(-5, 6):
                for dr, dc in ((t, t), (t, -t)):
                    rr, cc = int(er + dr), int(ec + dc)
                    if 0 <= rr < frame_map.shape[0] and 0 <= cc < frame_map.shape[1]:
                        frame_map[rr, cc] = (240, 160, 0)
        ego, _ = _resize_nearest(np.asarray(rgb, np.uint8), PANEL)
        h = max(ego.shape[0], frame_map.shape[0])
        frame = np.concatenate([_pad(ego, h), _pad(frame_map, h)], axis=1)
        if event:
            frame = _label(frame, event)
        self.frames.append(frame)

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


def film_trajectory(
    house: House,
    nav: NavGrid,
    rows: dict[str, np.ndarray],
    sim,
    title: str = "",
    goals: np.ndarray | None = None,
    event_step: int | None = None,
    event: str = "",
    hold: int = 8,
) -> EpisodeFilm:
    """An EpisodeFilm of a recorded trajectory, its views rendered again (the same renderer
    and poses give the frames the agent saw); the frame of `event_step` is marked with
    `event` and held `hold` frames. `rows`: position, yaw, pitch (T + 1,); `sim`: SimConfig."""
    from pirlnav.sim.render import Renderer
    from pirlnav.sim.world import build_world_bank

    renderer = Renderer(build_world_bank([house]), sim.height, sim.width, sim.hfov)
    pos = np.asarray(rows["position"], np.float64)
    cam = pos + np.array([0.0, sim.camera_height, 0.0])
    n = len(pos)
    rgb = renderer.render(np.zeros(n, np.int64), cam, rows["yaw"], rows["pitch"])["rgb"]
    film = EpisodeFilm(house, nav, title, goals)
    for t in range(n):
        mark = event if t == event_step else ""
        film.add(rgb[t], pos[t], float(rows["yaw"][t]), mark)
        if mark:
            film.frames += [film.frames[-1]] * hold
    return film
