"""Top-down maps of a house storey: rooms, walls, objects by category, navigable area."""

from __future__ import annotations

import numpy as np

from pirlnav.sim.categories import (
    CATEGORIES,
    GOAL_CATEGORIES,
    ROOM_TYPES,
    STRUCTURE_CATEGORIES,
)
from pirlnav.sim.house import House
from pirlnav.sim.navmesh import NavGrid

ROOM_COLOURS = np.array(
    [
        [0.93, 0.86, 0.80],  # bedroom
        [0.80, 0.90, 0.95],  # bathroom
        [0.95, 0.93, 0.78],  # kitchen
        [0.86, 0.93, 0.82],  # living room
        [0.93, 0.84, 0.88],  # dining room
        [0.86, 0.85, 0.95],  # office
        [0.90, 0.90, 0.90],  # hallway
    ]
)
assert len(ROOM_COLOURS) == len(ROOM_TYPES)


STRUCTURE_COLOURS = {
    "wall": (0.42, 0.42, 0.46),
    "floor": (0.25, 0.25, 0.28),
    "ceiling": (0.6, 0.6, 0.62),
    "stairs": (0.62, 0.45, 0.3),
    "door_frame": (0.5, 0.38, 0.3),
}


def category_colours() -> np.ndarray:
    """A fixed, distinguishable RGB colour per category (goal categories saturated)."""
    import matplotlib

    cmap = matplotlib.colormaps["tab10"]
    out = np.zeros((len(CATEGORIES), 3))
    for i, name in enumerate(CATEGORIES):
        if i < len(GOAL_CATEGORIES):
            out[i] = cmap(i)[:3]
        elif name in STRUCTURE_CATEGORIES:
            out[i] = STRUCTURE_COLOURS[name]
        else:
            out[i] = 0.55 + 0.35 * np.asarray(matplotlib.colormaps["Pastel2"](i % 8)[:3]) - 0.2
    return out


def storey_map(house: House, nav: NavGrid, storey: int) -> tuple[np.ndarray, tuple]:
    """RGB image (Z, X, 3) of a storey seen from above, and its matplotlib extent.

    Rows run along +z (so Habitat's forward, -z, points up), columns along +x.
    """
    X, _, Z = house.shape
    lo = int(house.storey_floor[storey])
    hi = min(lo + round(2.0 / house.voxel_size), int(house.storey_ceiling[storey]))
    inst = house.instance[:, lo:hi, :]
    cat = np.where(inst > 0, house.instance_category[inst], -1)
    is_object = (cat >= 0) & (cat < len(CATEGORIES) - len(STRUCTURE_CATEGORIES))
    # Category of the highest object voxel of each column below 2 m, else -1.
    any_obj = is_object.any(axis=1)
    ytop = (hi - lo - 1) - np.argmax(is_object[:, ::-1, :], axis=1)
    obj_cat = np.take_along_axis(cat, ytop[:, None, :], axis=1)[:, 0, :]
    obj_cat = np.where(any_obj, obj_cat, -1)
    body = min(round(1.2 / house.voxel_size), hi - lo - 1)
    wall = house.material[:, lo + body, :] > 0
    img = np.full((X, Z, 3), 0.25)
    xs = house.origin[0] + (np.arange(X) + 0.5) * house.voxel_size
    zs = house.origin[2] + (np.arange(Z) + 0.5) * house.voxel_size
    for r in range(len(house.room_type)):
        if house.room_storey[r] != storey:
            continue
        x0, z0, x1, z1 = house.room_rect[r]
        m = ((xs >= x0) & (xs <= x1))[:, None] & ((zs >= z0) & (zs <= z1))[None, :]
        img[m] = ROOM_COLOURS[house.room_type[r]]
    here = np.abs(nav.height - lo) <= nav.climb
    walk = (nav.navigable & here).any(axis=0)
    img[walk] = np.minimum(img[walk] * 1.06, 1.0)
    colours = category_colours()
    has_obj = obj_cat >= 0
    img[has_obj] = colours[obj_cat[has_obj]]
    img[wall] = 0.08
    stairs = (cat == CATEGORIES.index("stairs")).any(axis=1)
    img[stairs] = STRUCTURE_COLOURS["stairs"]
    vs = house.voxel_size
    extent = (house.origin[0], house.origin[0] + X * vs, house.origin[2] + Z * vs, house.origin[2])
    return np.transpose(img, (1, 0, 2)), extent


def draw_box(img: np.ndarray, r0: int, c0: int, r1: int, c1: int, colour, width: int = 1) -> None:
    """Outline rows r0..r1, columns c0..c1 (inclusive, inside the image) of an RGB image in
    place, `width` pixels inward: how maps mark a goal instance."""
    img[r0 : r0 + width, c0 : c1 + 1] = colour
    img[r1 - width + 1 : r1 + 1, c0 : c1 + 1] = colour
    img[r0 : r1 + 1, c0 : c0 + width] = colour
    img[r0 : r1 + 1, c1 - width + 1 : c1 + 1] = colour
