"""A picture of an episode: egocentric RGB, depth and semantics at the start, and a top-down map.

The map shows rooms (tinted by type), walls, objects coloured by category, the goal
instances (outlined), their view points, the start pose and, when given, a path.
"""

from __future__ import annotations

import math
import os

import numpy as np

from pirlnav.atomic import atomic_path
from pirlnav.config import SimConfig
from pirlnav.sim.categories import CATEGORIES, ROOM_TYPES
from pirlnav.sim.house import House
from pirlnav.sim.navmesh import NavGrid
from pirlnav.sim.render import Renderer
from pirlnav.sim.topdown import category_colours, storey_map
from pirlnav.sim.world import build_world_bank
from pirlnav.task.episodes import Episode, Goal


def save_figure_atomic(fig, path: str | os.PathLike, dpi: int = 110) -> None:
    """savefig to a temporary file beside `path`, then rename it into place."""
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, bbox_inches="tight")


def semantic_image(house: House, instance: np.ndarray) -> np.ndarray:
    """RGB float image of an instance-id image, coloured by category."""
    cat = np.where(instance > 0, house.instance_category[instance], -1)
    img = category_colours()[np.maximum(cat, 0)]
    img[cat < 0] = 0.0
    return img


def draw_episode(
    house: House,
    nav: NavGrid,
    episode: Episode,
    goals: list[Goal],
    path: np.ndarray | None = None,
    resolution: int = 256,
):
    """A matplotlib figure of one episode (see the module docstring)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    sim = SimConfig()
    renderer = Renderer(build_world_bank([house]), resolution, resolution, sim.hfov)
    cam = episode.start_position + np.array([0.0, sim.camera_height, 0.0])
    out = renderer.render(
        np.zeros(1, np.int64), cam[None], np.array([episode.start_yaw]), np.zeros(1)
    )
    start_storey = house.storey_at(episode.start_position[1])
    storeys = house.num_storeys
    fig = plt.figure(figsize=(8.5 + 6.5 * storeys, 5.6))
    grid = fig.add_gridspec(2, 4 + storeys, width_ratios=[1, 1, 1, 0.05] + [2.4] * storeys)
    panels = [
        (out["rgb"][0], "RGB (start)", {}),
        (out["depth"][0], "depth (m)", {"cmap": "viridis", "vmin": 0.0, "vmax": 6.0}),
        (semantic_image(house, out["instance"][0]), "semantic (by category)", {}),
    ]
    for i, (img, title, kw) in enumerate(panels):
        ax = fig.add_subplot(grid[:, i])
        ax.imshow(img, **kw)
        ax.set_title(title, fontsize=10)
        ax.axis("off")
    colours = category_colours()
    for storey in range(storeys):
        ax = fig.add_subplot(grid[:, 4 + storey])
        img, extent = storey_map(house, nav, storey)
        ax.imshow(img, extent=extent, interpolation="nearest")
        for r in np.flatnonzero(house.room_storey == storey):
            x0, z0, x1, z1 = house.room_rect[r]
            ax.text(
                (x0 + x1) / 2,
                (z0 + z1) / 2,
                ROOM_TYPES[house.room_type[r]].replace("_", " "),
                ha="center",
                va="center",
                fontsize=7,
                color="0.35",
            )
        for g in goals:
            b = house.instance_bbox[g.object_id]
            if house.storey_at(b[1]) != storey:
                continue
            ax.add_patch(
                Rectangle((b[0], b[2]), b[3] - b[0], b[5] - b[2], fill=False, lw=2.0, ec="red")
            )
            if len(g.view_points):
                ax.scatter(g.view_points[:, 0], g.view_points[:, 2], s=2, c="red", alpha=0.35, lw=0)
        if path is not None and len(path) > 1:
            on = np.abs(path[:, 1] - house.floor_height(storey)) < 1.3
            ax.plot(
                np.where(on, path[:, 0], np.nan),
                np.where(on, path[:, 2], np.nan),
                "-",
                color="royalblue",
                lw=1.6,
            )
        if storey == start_storey:
            sx, sz = episode.start_position[0], episode.start_position[2]
            fx, fz = -math.sin(episode.start_yaw), -math.cos(episode.start_yaw)
            ax.scatter([sx], [sz], s=60, c="royalblue", edgecolors="white", zorder=5)
            ax.arrow(sx, sz, 0.6 * fx, 0.6 * fz, width=0.05, color="royalblue", zorder=5)
        ax.set_title(f"storey {storey}", fontsize=9)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("z (m)")
    goal_id = CATEGORIES.index(episode.object_category)
    fig.suptitle(
        f"{house.name}, episode {episode.episode_id}: find a {episode.object_category} "
        f"(d0 {episode.geodesic_distance:.1f} m, {len(goals)} instances, "
        f"{sum(len(g.view_points) for g in goals)} view points)",
        fontsize=11,
        color=colours[goal_id] * 0.8,
    )
    fig.tight_layout()
    return fig
