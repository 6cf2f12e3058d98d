"""Hand-built houses with known geometry, for tests and examples.

A single rectangular room, walls outside [-w/2, w/2] x [-d/2, d/2], floor at y = 0, ceiling at
2.4 m, plus the axis-aligned boxes asked for; optionally a second storey joined by stairs.
"""

from __future__ import annotations

import numpy as np

from pirlnav.sim.categories import CATEGORY_ID, ROOM_TYPE_ID
from pirlnav.sim.house import House

SLAB = 0.2
CLEAR_HEIGHT = 2.4


def handmade_house(
    width: float = 4.0,
    depth: float = 4.0,
    boxes: list[tuple[str, float, float, float, float, float, float]] = (),  # type: ignore[assignment]
    voxel_size: float = 0.1,
    seed: int = 0,
) -> House:
    """One room of width (x) by depth (z) metres with boxes (category, xmin, ymin, zmin, xmax,
    ymax, zmax)."""
    vs = voxel_size
    slab = round(SLAB / vs)
    clear = round(CLEAR_HEIGHT / vs)
    nx, nz = round(width / vs) + 2, round(depth / vs) + 2
    ny = 2 * slab + clear
    origin = np.array([-width / 2 - vs, -slab * vs, -depth / 2 - vs])
    material = np.zeros((nx, ny, nz), np.uint16)
    instance = np.zeros((nx, ny, nz), np.int32)
    categories = [-1, CATEGORY_ID["floor"], CATEGORY_ID["ceiling"], CATEGORY_ID["wall"]]
    bboxes = [np.zeros(6)] * 4
    palette = [(0, 0, 0), (0.6, 0.45, 0.3), (0.95, 0.95, 0.93), (0.8, 0.78, 0.7)]
    material[:, :slab, :], instance[:, :slab, :] = 1, 1
    material[:, slab + clear :, :], instance[:, slab + clear :, :] = 2, 2
    for sl in (np.s_[0, :, :], np.s_[-1, :, :], np.s_[:, :, 0], np.s_[:, :, -1]):
        wall = np.zeros_like(material, dtype=bool)
        wall[sl] = True
        wall[:, :slab, :] = False
        wall[:, slab + clear :, :] = False
        material[wall], instance[wall] = 3, 3
    for cat, *box in boxes:
        lo = np.floor((np.array(box[:3]) - origin) / vs + 1e-6).astype(int)
        hi = np.ceil((np.array(box[3:]) - origin) / vs - 1e-6).astype(int)
        inst = len(categories)
        material[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]] = len(palette)
        instance[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]] = inst
        categories.append(CATEGORY_ID[cat])
        bboxes.append(np.concatenate([origin + lo * vs, origin + hi * vs]))
        palette.append(tuple(np.random.default_rng(inst).uniform(0.2, 0.9, 3)))
    n = len(palette)
    return House(
        seed=seed,
        preset="handmade",
        voxel_size=vs,
        origin=origin,
        material=material,
        instance=instance,
        storey_floor=np.array([slab], np.int32),
        storey_ceiling=np.array([slab + clear], np.int32),
        palette=np.array(palette, np.float32),
        texture=np.zeros(n, np.int8),
        texture_scale=np.ones(n, np.float32),
        instance_category=np.array(categories, np.int32),
        instance_room=np.array([-1, -1, -1, -1] + [0] * len(boxes), np.int32),
        instance_bbox=np.array(bboxes, np.float32),
        room_type=np.array([ROOM_TYPE_ID["living_room"]], np.int32),
        room_storey=np.array([0], np.int32),
        room_rect=np.array([[-width / 2, -depth / 2, width / 2, depth / 2]], np.float32),
    )
