"""Floor plans in integer decimetres: typed rooms per storey, interior doors, stairs, and the
placement of furniture items inside each room.

Plan frame: x in [0, width], z in [0, depth] dm from the house's min corner. Exterior walls are
1 dm thick; interior walls 2 dm, one dm per side so that each room paints its own wall colour.
All storeys share the footprint. A two-storey house has a stair hall strip along z = 0 on both
storeys; the flight runs along the exterior wall and rises towards +x.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import combinations
from types import MappingProxyType

import numpy as np
from scipy import ndimage

from .categories import GOAL_CATEGORIES
from .furniture import Item, element_rect, element_step, turn_points, turn_rect

DM = 0.1
"""Metres per plan unit."""
EXTERIOR, INTERIOR = 1, 2
DOOR_WIDTH = (9, 12)
DOOR_HEIGHT = 2.0
CORNER_CLEAR = 3
DOOR_CLEAR = 10
STAIR_STEPS, STAIR_RUN = 13, 3
STAIR_LENGTH = STAIR_STEPS * STAIR_RUN
"""dm: every flight's horizontal length, whatever its treads (StairStyle)."""
STAIR_CLEAR = 12
PASSAGE = 7
"""Cells: free floor must stay connected through passages at least this wide (0.7 m)."""
REACH = 1.0
"""Metres: a goal object needs walkable floor this close on at least one side."""
BODY_RADIUS = 0.18
"""Metres: the agent's radius (REFERENCE.md), for the no-stranded-floor check."""
BODY_SPAN = (0.2, 0.88)
"""Metres above the floor where an obstacle stops the body: from its climb to its height."""
_MAX_TRIES = 24

ROOM_AREA = MappingProxyType(
    {
        "bedroom": (9.0, 14.0),
        "bathroom": (4.0, 6.5),
        "kitchen": (8.0, 12.0),
        "living_room": (15.0, 24.0),
        "dining_room": (9.0, 13.0),
        "office": (7.0, 10.0),
        "hallway": (5.0, 8.0),
    }
)
"""Target floor area range (m²) per room type."""
ROOM_MIN_SIDE = MappingProxyType(
    {
        "bedroom": 28,
        "bathroom": 19,
        "kitchen": 24,
        "living_room": 30,
        "dining_room": 27,
        "office": 23,
        "hallway": 18,
    }
)
"""Shortest allowed side (dm) per room type."""


@dataclass(frozen=True)
class Room:
    """A rectangular room: type, storey and interior rectangle (x0, z0, x1, z1) in dm."""

    room_type: str
    storey: int
    rect: tuple[int, int, int, int]


@dataclass(frozen=True)
class Door:
    """A doorway through the wall between two rooms of a storey."""

    storey: int
    rooms: tuple[int, int]
    axis: int
    """0: the wall is a plane of constant x; 1: of constant z."""
    wall: tuple[int, int]
    """Extent of the wall across its thickness along `axis` (dm)."""
    span: tuple[int, int]
    """Extent of the opening along the wall (dm)."""


@dataclass(frozen=True)
class StairStyle:
    """How a generator version builds its flights: the run of each tread and the width."""

    runs: tuple[int, ...]
    """dm run of each tread from the bottom; they sum to STAIR_LENGTH, and the storey's rise
    is shared evenly between them."""
    width: tuple[int, int]
    """dm range (both ends included) of a flight's width between its walls."""


# fmt: off
STAIR_STYLES = MappingProxyType({
    # v1: 13 treads of 0.3 m, each rising 0.2 m, exactly the body's largest climb (0.2 m).
    1: StairStyle((STAIR_RUN,) * STAIR_STEPS, (10, 12)),
    # v2: 26 treads of 0.2 and 0.1 m in turn, each rising 0.1 m: the same 33.7-degree slope in
    # steps of half the climb limit, the nearest a 0.1 m voxel grid comes to the sloped ramp
    # habitat-sim's navmesh makes of a flight (docs/benchmark.md, "Stairs").
    2: StairStyle((2, 1) * STAIR_STEPS, (10, 12)),
})
# fmt: on
"""The stair style of each house generator version."""


@dataclass(frozen=True)
class Stairs:
    """A straight flight from storey `lower` to `lower + 1`, rising along +x from x."""

    lower: int
    x: int
    z: int
    width: int


@dataclass(frozen=True)
class FloorPlan:
    """Footprint (dm, exterior walls included), rooms, doors and stairs of a house."""

    width: int
    depth: int
    storeys: int
    rooms: tuple[Room, ...]
    doors: tuple[Door, ...]
    stairs: tuple[Stairs, ...]
    halls: tuple[int, ...]
    """Room index of each storey's stair hall, -1 without stairs."""


@dataclass(frozen=True)
class Placement:
    """Where an item went: quarter turns and min corner (cells) in its room's grid."""

    item: Item
    turn: int
    x: int
    z: int


def make_floorplan(
    programme: Sequence[Sequence[str]],
    rng: np.random.Generator,
    style: StairStyle = STAIR_STYLES[1],
) -> FloorPlan:
    """Lay out the rooms of each storey (programme[s] lists room types; with two storeys each
    list starts with the stair hall "hallway"), connect them by doors and place the stairs
    (their width drawn from `style`)."""
    storeys = len(programme)
    if not 1 <= storeys <= 2:
        raise ValueError(f"{storeys} storeys: only 1 or 2 are supported")
    if storeys > 1 and any(types[0] != "hallway" for types in programme):
        raise ValueError("each storey of a multi-storey programme starts with its stair hall")
    areas = [[float(rng.uniform(*ROOM_AREA[t])) for t in types] for types in programme]
    stair_w = int(rng.integers(style.width[0], style.width[1] + 1))
    hall_depth = stair_w + 1 + int(rng.integers(12, 17))
    for attempt in range(48):
        scale = 1.0 + 0.08 * (attempt // 8)
        plan = _try_plan(programme, areas, stair_w, hall_depth, scale, rng)
        if plan is not None:
            return plan
    raise RuntimeError(f"no floor plan found for {programme}")


def _try_plan(programme, areas, stair_w, hall_depth, scale, rng) -> FloorPlan | None:
    storeys = len(programme)
    ratio = float(rng.uniform(1.0, 1.5))
    if storeys == 1:
        area = sum(areas[0]) * 115.0 * scale
        w = math.sqrt(area * ratio)
        d = area / w
    else:
        area = max(sum(a[1:]) for a in areas) * 115.0 * scale
        w = max(math.sqrt(area * ratio), STAIR_LENGTH + 2 * STAIR_CLEAR + 4)
        d = max(area / w, 30.0) + hall_depth + INTERIOR
    width, depth = round(w) + 2 * EXTERIOR, round(d) + 2 * EXTERIOR
    rooms: list[Room] = []
    halls = []
    for s, types in enumerate(programme):
        region = (EXTERIOR, EXTERIOR, width - EXTERIOR, depth - EXTERIOR)
        todo = list(zip(types, areas[s]))
        if storeys > 1:
            halls.append(len(rooms))
            rooms.append(
                Room("hallway", s, (EXTERIOR, EXTERIOR, width - EXTERIOR, EXTERIOR + hall_depth))
            )
            region = (
                EXTERIOR,
                EXTERIOR + hall_depth + INTERIOR,
                width - EXTERIOR,
                depth - EXTERIOR,
            )
            todo = todo[1:]
        else:
            halls.append(-1)
        order = rng.permutation(len(todo))
        leaves = _partition(region, [todo[i] for i in order], rng)
        if leaves is None:
            return None
        rooms += [Room(t, s, rect) for t, rect in leaves]
    doors: list[Door] = []
    for s in range(storeys):
        made = _connect(rooms, [i for i, r in enumerate(rooms) if r.storey == s], rng)
        if made is None:
            return None
        doors += made
    stairs = ()
    if storeys > 1:
        x = int(
            rng.integers(EXTERIOR + STAIR_CLEAR, width - EXTERIOR - STAIR_CLEAR - STAIR_LENGTH + 1)
        )
        stairs = (Stairs(0, x, EXTERIOR, stair_w),)
    return FloorPlan(width, depth, storeys, tuple(rooms), tuple(doors), stairs, tuple(halls))


def _partition(rect, todo, rng) -> list[tuple[str, tuple[int, int, int, int]]] | None:
    """Treemap split of a rectangle into rooms with areas proportional to their targets."""
    x0, z0, x1, z1 = rect
    if len(todo) == 1:
        kind = todo[0][0]
        short, long = sorted((x1 - x0, z1 - z0))
        if short < ROOM_MIN_SIDE[kind] or long > (5.0 if kind == "hallway" else 3.0) * short:
            return None
        return [(kind, rect)]
    cum = np.cumsum([a for _, a in todo])
    frac = cum[:-1] / cum[-1]
    k = 1 + int(np.argmin(np.abs(frac - 0.5) + rng.uniform(0.0, 0.15, len(frac))))
    first, second = todo[:k], todo[k:]
    axes = (0, 1) if x1 - x0 >= z1 - z0 else (1, 0)
    for axis in axes:
        lo_edge, hi_edge = (x0, x1) if axis == 0 else (z0, z1)
        lo = lo_edge + max(ROOM_MIN_SIDE[t] for t, _ in first)
        hi = hi_edge - INTERIOR - max(ROOM_MIN_SIDE[t] for t, _ in second)
        if lo > hi:
            continue
        p = min(max(lo_edge + round(frac[k - 1] * (hi_edge - lo_edge - INTERIOR)), lo), hi)
        if axis == 0:
            ra, rb = (x0, z0, p, z1), (p + INTERIOR, z0, x1, z1)
        else:
            ra, rb = (x0, z0, x1, p), (x0, p + INTERIOR, x1, z1)
        a = _partition(ra, first, rng)
        b = _partition(rb, second, rng) if a is not None else None
        if b is not None:
            return a + b
    return None


def _shared_wall(a, b):
    """(axis, wall, overlap) of the interior wall between two rooms, or None."""
    for axis in (0, 1):
        lo_a, hi_a, lo_b, hi_b = a[axis], a[axis + 2], b[axis], b[axis + 2]
        o = 1 - axis
        overlap = (max(a[o], b[o]), min(a[o + 2], b[o + 2]))
        if overlap[1] - overlap[0] < DOOR_WIDTH[0] + 2 * CORNER_CLEAR:
            continue
        if hi_a + INTERIOR == lo_b:
            return axis, (hi_a, lo_b), overlap
        if hi_b + INTERIOR == lo_a:
            return axis, (hi_b, lo_a), overlap
    return None


def _connect(rooms: Sequence[Room], ids: Sequence[int], rng) -> list[Door] | None:
    """Doors along a random spanning tree of a storey's room adjacency (hallways and living rooms
    as hubs, bathrooms and bedrooms as leaves where possible), plus sometimes one extra door."""
    edges = []
    for i, j in combinations(ids, 2):
        shared = _shared_wall(rooms[i].rect, rooms[j].rect)
        if shared is None:
            continue
        kinds = {rooms[i].room_type, rooms[j].room_type}
        pair = (rooms[i].room_type, rooms[j].room_type)
        w = float(rng.random()) - 1.0 * ("hallway" in kinds) - 0.5 * ("living_room" in kinds)
        w += 1.0 * pair.count("bathroom") + 0.4 * pair.count("bedroom")
        edges.append((w, i, j, shared))
    edges.sort(key=lambda e: e[0])
    parent = {i: i for i in ids}

    def root(i: int) -> int:
        while parent[i] != i:
            i = parent[i]
        return i

    chosen, spare = [], []
    for e in edges:
        a, b = root(e[1]), root(e[2])
        if a != b:
            parent[a] = b
            chosen.append(e)
        else:
            spare.append(e)
    if len({root(i) for i in ids}) > 1:
        return None
    spare = [
        e
        for e in spare
        if not {rooms[e[1]].room_type, rooms[e[2]].room_type} & {"bathroom", "bedroom"}
    ]
    if spare and rng.random() < 0.35:
        chosen.append(spare[0])
    doors = []
    for _, i, j, (axis, wall, (o0, o1)) in chosen:
        dw = int(rng.integers(DOOR_WIDTH[0], min(DOOR_WIDTH[1], o1 - o0 - 2 * CORNER_CLEAR) + 1))
        d0 = int(rng.integers(o0 + CORNER_CLEAR, o1 - CORNER_CLEAR - dw + 1))
        doors.append(Door(rooms[i].storey, (i, j), axis, wall, (d0, d0 + dw)))
    return doors


def room_constraints(
    plan: FloorPlan, index: int
) -> tuple[np.ndarray, np.ndarray, list[tuple[int, int]]]:
    """Per-cell grids of a room: blocked (stair structure), keep-clear (in front of doors and
    stair ends) and the anchor cells that its walkable floor must connect."""
    x0, z0, x1, z1 = plan.rooms[index].rect
    nx, nz = x1 - x0, z1 - z0
    blocked, keep = np.zeros((nx, nz), bool), np.zeros((nx, nz), bool)
    anchors: list[tuple[int, int]] = []

    def mark(grid, ax0, az0, ax1, az1) -> None:
        grid[max(ax0 - x0, 0) : max(ax1 - x0, 0), max(az0 - z0, 0) : max(az1 - z0, 0)] = True

    for door in plan.doors:
        if index not in door.rooms:
            continue
        s0, s1 = door.span
        mid = (s0 + s1) // 2
        if door.axis == 0:
            near = x1 == door.wall[0]
            mark(
                keep,
                x1 - DOOR_CLEAR if near else x0,
                s0 - 1,
                x1 if near else x0 + DOOR_CLEAR,
                s1 + 1,
            )
            anchors.append((nx - 4 if near else 3, mid - z0))
        else:
            near = z1 == door.wall[0]
            mark(
                keep,
                s0 - 1,
                z1 - DOOR_CLEAR if near else z0,
                s1 + 1,
                z1 if near else z0 + DOOR_CLEAR,
            )
            anchors.append((mid - x0, nz - 4 if near else 3))
    for st in plan.stairs:
        zs = (st.z, st.z + st.width + 1)
        if index == plan.halls[st.lower]:
            mark(blocked, st.x, zs[0], st.x + STAIR_LENGTH, zs[1])
            mark(keep, st.x - STAIR_CLEAR, zs[0], st.x, zs[1])
            anchors.append((st.x - 4 - x0, st.z + st.width // 2 - z0))
        if index == plan.halls[st.lower + 1]:
            mark(blocked, st.x - 1, zs[0], st.x + STAIR_LENGTH, zs[1])
            mark(keep, st.x + STAIR_LENGTH, zs[0], st.x + STAIR_LENGTH + STAIR_CLEAR, zs[1])
            anchors.append((st.x + STAIR_LENGTH + 3 - x0, st.z + st.width // 2 - z0))
    return blocked, keep, anchors


def _core(free: np.ndarray) -> np.ndarray:
    """Cells whose PASSAGE×PASSAGE neighbourhood is free: centres of ≥ 0.7 m wide passages."""
    return ndimage.minimum_filter(free.astype(np.uint8), size=PASSAGE, mode="constant", cval=0) > 0


def _body_disc(radius: float) -> np.ndarray:
    """Cells a body centred on a cell overlaps (nearest point within radius cells)."""
    n = int(np.ceil(radius + 0.5))
    near = np.maximum(np.abs(np.arange(-n, n + 1)) - 0.5, 0.0)
    return near[:, None] ** 2 + near[None, :] ** 2 < radius**2


_BODY = _body_disc(BODY_RADIUS / DM)


def _connected(free: np.ndarray) -> bool:
    """Whether every spot of free floor where the body fits is one connected piece."""
    body = ndimage.binary_erosion(free, structure=_BODY, border_value=0)
    return ndimage.label(body)[1] == 1


def _side_band(rect, side: int):
    x0, z0, x1, z1 = rect
    return [
        (x0, z1, x1, z1 + REACH),
        (x1, z0, x1 + REACH, z1),
        (x0, z0 - REACH, x1, z0),
        (x0 - REACH, z0, x0, z1),
    ][side]


def _cells(rect, step, shape) -> tuple[slice, slice] | None:
    """Grid cells covered by an item-frame rectangle once the item is placed, or None."""
    x0, z0, x1, z1 = turn_rect(rect, [step])
    i0, i1 = max(0, math.floor(x0 / DM + 1e-6)), min(shape[0], math.ceil(x1 / DM - 1e-6))
    k0, k1 = max(0, math.floor(z0 / DM + 1e-6)), min(shape[1], math.ceil(z1 / DM - 1e-6))
    return (slice(i0, i1), slice(k0, k1)) if i1 > i0 and k1 > k0 else None


def _part_cells(item: Item, step, shape) -> tuple[np.ndarray, np.ndarray]:
    """Cells under the floor-standing parts of a placed item, rounded as its voxels will be at
    0.1 m: all of them (nothing else may go there) and those that stop the body (parts within
    its climb-to-height span; round parts as discs)."""
    taken, solid = np.zeros(shape, bool), np.zeros(shape, bool)
    for e in item.elements:
        if e.y > 0.0:
            continue
        for part in e.model.parts:
            b = part.box
            x0, z0, x1, z1 = turn_rect(
                turn_rect((b[0], b[2], b[3], b[5]), [element_step(e)]), [step]
            )
            i0, k0 = math.floor(x0 / DM + 0.5), math.floor(z0 / DM + 0.5)
            cells = (
                slice(i0, max(math.floor(x1 / DM + 0.5), i0 + 1)),
                slice(k0, max(math.floor(z1 / DM + 0.5), k0 + 1)),
            )
            taken[cells] = True
            y0, y1 = math.floor(b[1] / DM + 0.5) * DM, math.floor(b[4] / DM + 0.5) * DM
            if y1 <= BODY_SPAN[0] + 1e-6 or y0 >= BODY_SPAN[1]:
                continue
            if part.shape == "box":
                solid[cells] = True
                continue
            cx = (np.arange(shape[0])[cells[0]] + 0.5)[:, None] * DM
            cz = (np.arange(shape[1])[cells[1]] + 0.5)[None, :] * DM
            if part.shape == "cylinder":
                rx, rz = max((x1 - x0) / 2, 1e-6), max((z1 - z0) / 2, 1e-6)
                disc = ((cx - (x0 + x1) / 2) / rx) ** 2 + ((cz - (z0 + z1) / 2) / rz) ** 2 <= 1.0
            else:
                balls = np.asarray(part.spheres)
                sx, sz = turn_points(
                    *turn_points(balls[:, 0], balls[:, 2], [element_step(e)]), [step]
                )
                dy = np.maximum(
                    np.maximum(BODY_SPAN[0] - balls[:, 1], balls[:, 1] - BODY_SPAN[1]), 0.0
                )
                r2 = balls[:, 3] ** 2 - dy**2
                disc = np.zeros((cx.shape[0], cz.shape[1]), bool)
                for x, z, rr in zip(sx, sz, r2):
                    if rr > 0:
                        disc |= (cx - x) ** 2 + (cz - z) ** 2 <= rr
            solid[cells] |= disc
    return taken, solid


def _bands(item: Item, step, shape) -> list[list[tuple[slice, slice]]]:
    """For each goal element of a placed item, the cell bands next to its open sides."""
    out = []
    for e in item.elements:
        if e.model.category in GOAL_CATEGORIES:
            rect = e.reach or element_rect(e)
            bands = (_cells(_side_band(rect, side), step, shape) for side in e.open_sides)
            out.append([b for b in bands if b is not None])
    return out


def _candidates(item: Item, bad: np.ndarray, last_side: int, rng) -> list[tuple[int, int, int]]:
    """Free (turn, x, z) footprint positions of an item, best first by its bias."""
    nx, nz = bad.shape
    iw, idp = round(item.width / DM), round(item.depth / DM)
    sat = np.pad(bad.astype(np.int32).cumsum(0).cumsum(1), ((1, 0), (1, 0)))
    found, scores = [], []
    for k in range(4) if item.against_wall else range(2):
        fw, fd = (iw, idp) if k % 2 == 0 else (idp, iw)
        if fw > nx or fd > nz:
            continue
        ok = (sat[fw:, fd:] - sat[:-fw, fd:] - sat[fw:, :-fd] + sat[:-fw, :-fd]) == 0
        if item.against_wall:
            line = {0: ok[:, 0], 1: ok[0, :], 2: ok[:, -1], 3: ok[-1, :]}[k]
            t = np.flatnonzero(line)
            span = max(len(line) - 1, 1)
            xs = {0: t, 1: np.zeros_like(t), 2: t, 3: np.full_like(t, nx - fw)}[k]
            zs = {0: np.zeros_like(t), 1: t, 2: np.full_like(t, nz - fd), 3: t}[k]
            pos = t / span
            score = rng.random(len(t))
            if item.bias == "centred":
                score += 2.0 * np.abs(pos - 0.5)
            elif item.bias == "corner":
                score += 2.0 * np.minimum(pos, 1.0 - pos)
            elif item.bias == "facing" and last_side >= 0 and k == (last_side + 2) % 4:
                score -= 1.0
        else:
            xs, zs = np.nonzero(ok)
            dx = (xs + fw / 2) / nx - 0.5
            dz = (zs + fd / 2) / nz - 0.5
            score = 0.5 * rng.random(len(xs)) + np.hypot(dx, dz)
        found += [(k, int(x), int(z)) for x, z in zip(xs, zs)]
        scores.append(score)
    if not found:
        return []
    order = np.argsort(np.concatenate(scores), kind="stable")
    return [found[i] for i in order[:_MAX_TRIES]]


def furnish_room(
    blocked: np.ndarray,
    keep: np.ndarray,
    anchors: Sequence[tuple[int, int]],
    items: Sequence[Item],
    rng: np.random.Generator,
) -> list[Placement] | None:
    """Place items in order (see `room_constraints` for the grids); None if a required one fails.

    A placement is kept only if the room's floor, eroded to 0.7 m passages, stays one connected
    piece holding every anchor, no floor the body fits on is cut off from the rest, and every
    goal object placed so far keeps walkable floor within 1 m of one of its open sides.
    """
    taken, solid = blocked.copy(), blocked.copy()
    reach: list[list[tuple[slice, slice]]] = []
    placed: list[Placement] = []
    last_side = -1
    for item in items:
        for k, x, z in _candidates(item, taken | keep, last_side, rng):
            step = (k, item.width, item.depth, x * DM, z * DM)
            new_taken, new_solid = _part_cells(item, step, solid.shape)
            trial = solid | new_solid
            core = _core(~trial)
            if not all(core[a] for a in anchors) or ndimage.label(core)[1] != 1:
                continue
            if not _connected(~trial):
                continue
            bands = _bands(item, step, solid.shape)
            if not all(any(core[b].any() for b in group) for group in reach + bands):
                continue
            taken, solid, reach = taken | new_taken, trial, reach + bands
            placed.append(Placement(item, k, x, z))
            if item.against_wall:
                last_side = k
            break
        else:
            if item.required:
                return None
    return placed
