"""Procedural houses: size presets, room programmes, room-type furniture priors, voxel painting
and the on-disk cache.

Everything is drawn from `np.random.default_rng([version, preset.number, seed])`, so a
(generator version, preset, seed) triple fixes every voxel. Vertical layout per storey: a slab
of round(0.2 / voxel) layers, then round(2.4 / voxel) clear layers; the roof slab closes the
grid.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np
from scipy import ndimage

from . import floorplan as fp
from . import furniture as fu
from .categories import (
    CATEGORY_ID,
    ROOM_TYPE_ID,
    TEXTURE_NOISE,
    TEXTURE_PLAIN,
    TEXTURE_STRIPES,
)
from .floorplan import DM, FloorPlan, Placement
from .house import (
    GENERATOR_VERSION,
    House,
    HouseFileError,
    check_generator_version,
    house_path,
    load_house,
    save_house,
)

SLAB = 0.2
STOREY_CLEAR = 2.4
_PLAN_ATTEMPTS = 12
_ROOM_ATTEMPTS = 4


@dataclass(frozen=True)
class HousePreset:
    """A size class of houses: odds of two storeys and the room programme of each case."""

    number: int
    """Stable id mixed into the seed sequence; never reuse one."""
    two_storey_p: float
    single: tuple[str, ...]
    single_extra: tuple[int, int]
    lower: tuple[str, ...]
    lower_extra: tuple[int, int]
    upper: tuple[str, ...]
    upper_extra: tuple[int, int]


_BED2, _LIVING = (
    ("hallway", "bedroom", "bedroom", "bathroom"),
    ("hallway", "living_room", "kitchen"),
)
# fmt: off
HOUSE_PRESETS = MappingProxyType({
    "S": HousePreset(1, 0.0, ("living_room", "bedroom", "bathroom"), (0, 3), (), (0, 0),
                     (), (0, 0)),
    "M": HousePreset(2, 0.5, ("living_room", "kitchen", "bedroom", "bathroom"), (1, 4),
                     _LIVING, (0, 2), _BED2, (0, 1)),
    "L": HousePreset(3, 1.0, (), (0, 0), (*_LIVING, "dining_room"), (1, 2), _BED2, (1, 2)),
})
# fmt: on
"""Named presets: S one storey 3–6 rooms; M 5–10 rooms on one or two storeys; L two storeys."""

_SINGLE_POOL = (
    ("kitchen", 5.0),
    ("bedroom", 3.0),
    ("office", 2.0),
    ("dining_room", 2.0),
    ("hallway", 1.0),
    ("bathroom", 1.0),
)
_LOWER_POOL = (("dining_room", 3.0), ("office", 2.0), ("bathroom", 2.0), ("bedroom", 1.0))
_UPPER_POOL = (("bedroom", 3.0), ("office", 2.0), ("bathroom", 1.5))


def _preset(name: str) -> HousePreset:
    if name not in HOUSE_PRESETS:
        raise ValueError(f"unknown house preset {name!r}; known: {', '.join(HOUSE_PRESETS)}")
    return HOUSE_PRESETS[name]


def _extras(pool, lo_hi, base, rng) -> list[str]:
    """Draw extra room types; only bedrooms and bathrooms repeat ones already in `base`."""
    pool = [p for p in pool if p[0] in ("bedroom", "bathroom") or p[0] not in base]
    n = int(rng.integers(lo_hi[0], lo_hi[1] + 1))
    p = np.array([w for _, w in pool])
    return [pool[i][0] for i in rng.choice(len(pool), size=n, replace=False, p=p / p.sum())]


def _programme(spec: HousePreset, rng) -> list[list[str]]:
    if rng.random() < spec.two_storey_p:
        return [
            list(spec.lower) + _extras(_LOWER_POOL, spec.lower_extra, spec.lower, rng),
            list(spec.upper) + _extras(_UPPER_POOL, spec.upper_extra, spec.upper, rng),
        ]
    return [list(spec.single) + _extras(_SINGLE_POOL, spec.single_extra, spec.single, rng)]


# --- room-type priors -----------------------------------------------------------------------


def _cdm(x: float) -> float:
    return math.ceil(x / DM - 1e-6) * DM


def _row(models, required=False, bias="random", stack=()) -> fu.Item:
    """Models side by side along a wall; stack holds (index, model) set on top of model index."""
    elements, x = [], 0.0
    for m in models:
        elements.append(fu.Element(m, x, 0.0))
        x += m.size[0] + 0.02
    for i, top in stack:
        base = elements[i]
        w, h, d = base.model.size
        reach = (base.x, 0.0, base.x + w, d)
        elements.append(
            fu.Element(
                top, base.x + (w - top.size[0]) / 2, max(0.0, (d - top.size[2]) / 2), h, reach=reach
            )
        )
    depth = max(m.size[2] for m in models)
    return fu.Item(tuple(elements), _cdm(x - 0.02), _cdm(depth), True, required, bias)


def _free(model: fu.Model) -> fu.Item:
    """One free-standing model, placed towards the middle of the room."""
    w, _, d = model.size
    return fu.Item((fu.Element(model, 0.0, 0.0),), _cdm(w), _cdm(d), False, False, "centred")


def _dining(rng, kind: str, required: bool) -> fu.Item:
    """A table with chairs on its long sides and maybe its ends, facing it."""
    t = fu.table(rng, kind)
    tw, _, td = t.size
    n = max(1, min(3, int(tw // 0.6)))
    ends = [rng.random() < 0.5, rng.random() < 0.5] if kind == "dining" else [False, False]
    chairs = [fu.chair(rng) for _ in range(2 * n + sum(ends))]
    cd = max(c.size[2] for c in chairs) + 0.05
    mx, mz = (cd if any(ends) else 0.0), cd
    els = [fu.Element(t, mx, mz)]
    it = iter(chairs)
    for i in range(n):
        cx = mx + (i + 0.5) * tw / n
        a, b = next(it), next(it)
        els.append(fu.Element(a, cx - a.size[0] / 2, mz - 0.05 - a.size[2], open_sides=(2, 1, 3)))
        els.append(fu.Element(b, cx - b.size[0] / 2, mz + td + 0.05, turn=2, open_sides=(0, 1, 3)))
    for side, on in enumerate(ends):
        if on:
            c = next(it)
            x = mx - 0.05 - c.size[2] if side == 0 else mx + tw + 0.05
            turn, sides = (1, (3, 0, 2)) if side == 0 else (3, (1, 0, 2))
            z = mz + td / 2 - c.size[0] / 2
            els.append(fu.Element(c, x, z, turn=turn, open_sides=sides))
    return fu.Item(tuple(els), _cdm(tw + 2 * mx), _cdm(td + 2 * mz), False, required, "centred")


def _desk_group(rng, monitor: bool) -> fu.Item:
    """A desk against the wall, a chair in front facing it, maybe a monitor on it."""
    d, c = fu.desk(rng), fu.chair(rng)
    dw, dh, dd = d.size
    els = [
        fu.Element(d, 0.0, 0.0),
        fu.Element(c, (dw - c.size[0]) / 2, dd + 0.05, turn=2, open_sides=(0, 1, 3)),
    ]
    if monitor:
        m = fu.tv_monitor(rng, (0.45, 0.7))
        els.append(fu.Element(m, (dw - m.size[0]) / 2, 0.05, dh, reach=(0.0, 0.0, dw, dd)))
    return fu.Item(tuple(els), _cdm(dw), _cdm(dd + 0.05 + c.size[2]), True, True)


def _tv_stand(rng, screen=(0.8, 1.4)) -> fu.Item:
    tv = fu.tv_monitor(rng, screen)
    cab = fu.cabinet(
        rng, (max(1.0, tv.size[0] + 0.1), max(1.2, tv.size[0] + 0.3)), (0.45, 0.6), (0.4, 0.5)
    )
    return _row([cab], bias="facing", stack=[(0, tv)])


def room_items(
    room_type: str, size: tuple[float, float], rng: np.random.Generator
) -> list[fu.Item]:
    """Furniture items for a room of a type and size (m), required ones first."""
    r = rng.random
    area, short = size[0] * size[1], min(size)
    items: list[fu.Item] = []
    if room_type == "bedroom":
        stands = [fu.nightstand(rng) for _ in range(int(rng.choice(3, p=[0.15, 0.35, 0.5])))]
        row = stands[:1] + [fu.bed(rng, 1.8 if short >= 3.2 else 1.2)] + stands[1:]
        lamps = [
            (i, fu.lamp(rng, "table"))
            for i, m in enumerate(row)
            if m.category == "nightstand" and r() < 0.4
        ]
        items.append(_row(row, True, "centred", lamps))
        items += [_row([fu.wardrobe(rng)])] if r() < 0.8 else []
        items += [_row([fu.chair(rng)])] if r() < 0.3 else []
        items += [_row([fu.plant(rng)], bias="corner")] if r() < 0.4 else []
        items += [_tv_stand(rng, (0.6, 1.0))] if r() < 0.25 else []
    elif room_type == "bathroom":
        items.append(_row([fu.toilet(rng)], True))
        items += [_row([fu.sink(rng, "bathroom")])] if r() < 0.95 else []
        items += [_row([fu.bathtub(rng)])] if area >= 5.0 and max(size) >= 2.2 and r() < 0.5 else []
        items += [_row([fu.plant(rng)], bias="corner")] if r() < 0.3 else []
        items += [_row([fu.cabinet(rng, (0.4, 0.7), (0.6, 0.9), (0.3, 0.4))])] if r() < 0.2 else []
    elif room_type == "kitchen":
        run = [fu.counter(rng, float(rng.uniform(0.6, 1.2))), fu.sink(rng, "kitchen")]
        run += [fu.counter(rng, float(rng.uniform(0.6, 1.2)))] if r() < 0.6 else []
        items.append(_row(run, True))
        items += [_row([fu.fridge(rng)])] if r() < 0.95 else []
        items += [_row([fu.counter(rng)])] if r() < 0.3 else []
        items += [_dining(rng, "kitchen", False)] if area >= 9.0 and r() < 0.45 else []
        items += [_row([fu.plant(rng)], bias="corner")] if r() < 0.2 else []
    elif room_type == "living_room":
        items.append(_row([fu.sofa(rng)], True, "centred"))
        items += [_tv_stand(rng)] if r() < 0.85 else []
        items += [_row([fu.armchair(rng)])] if r() < 0.6 else []
        items += [_free(fu.table(rng, "coffee"))] if r() < 0.6 else []
        items += [_row([fu.plant(rng)], bias="corner")] if r() < 0.7 else []
        items += [_row([fu.lamp(rng)], bias="corner")] if r() < 0.5 else []
        items += [_row([fu.shelf(rng)])] if r() < 0.5 else []
    elif room_type == "dining_room":
        items.append(_dining(rng, "dining", True))
        items += [_row([fu.plant(rng)], bias="corner")] if r() < 0.5 else []
        items += [_row([fu.cabinet(rng)])] if r() < 0.6 else []
        items += [_row([fu.shelf(rng)])] if r() < 0.2 else []
    elif room_type == "office":
        items.append(_desk_group(rng, r() < 0.6))
        items += [_row([fu.shelf(rng)])] if r() < 0.8 else []
        items += [_row([fu.plant(rng)], bias="corner")] if r() < 0.5 else []
        items += [_row([fu.lamp(rng)], bias="corner")] if r() < 0.3 else []
    elif room_type == "hallway":
        items += [_row([fu.plant(rng)], bias="corner")] if r() < 0.5 else []
        items += [_row([fu.cabinet(rng, (0.6, 1.2), (0.7, 1.0), (0.3, 0.4))])] if r() < 0.5 else []
        items += [_row([fu.shelf(rng)])] if r() < 0.2 else []
        items += [_row([fu.lamp(rng)], bias="corner")] if r() < 0.2 else []
    else:
        raise ValueError(f"unknown room type {room_type!r}")
    return items


def _furnish(plan: FloorPlan, rng) -> list[list[Placement]] | None:
    out = []
    for index, room in enumerate(plan.rooms):
        blocked, keep, anchors = fp.room_constraints(plan, index)
        x0, z0, x1, z1 = room.rect
        size = ((x1 - x0) * DM, (z1 - z0) * DM)
        for _ in range(_ROOM_ATTEMPTS):
            placed = fp.furnish_room(
                blocked, keep, anchors, room_items(room.room_type, size, rng), rng
            )
            if placed is not None:
                break
        else:
            return None
        out.append(placed)
    return out


# --- structure finishes ---------------------------------------------------------------------


def _wall_finish(rng) -> fu.Finish:
    u = rng.random()
    kind = TEXTURE_PLAIN if u < 0.5 else TEXTURE_NOISE if u < 0.8 else TEXTURE_STRIPES
    return fu.tone(rng, (0.0, 1.0), (0.03, 0.35), (0.6, 0.93), kind, (0.12, 0.4))


def _floor_finish(room_type: str, rng) -> fu.Finish:
    tiles = {"bathroom": 1.0, "kitchen": 0.8, "hallway": 0.3, "dining_room": 0.15}
    return fu.tile_finish(rng) if rng.random() < tiles.get(room_type, 0.0) else fu.wood_finish(rng)


def _ceiling_finish(rng) -> fu.Finish:
    return fu.tone(rng, (0.0, 1.0), (0.0, 0.04), (0.9, 0.97))


# --- painting -------------------------------------------------------------------------------


class _Tables:
    """Palette and instance rows collected while painting one house."""

    def __init__(self) -> None:
        self.finishes: list[fu.Finish] = [fu.Finish((0.0, 0.0, 0.0), TEXTURE_PLAIN, 1.0)]
        self.instances: list[tuple[int, int]] = [(-1, -1)]

    def material(self, f: fu.Finish) -> int:
        """A new palette row for a finish."""
        self.finishes.append(f)
        return len(self.finishes) - 1

    def instance(self, category: str, room: int) -> int:
        """A new instance id of a category in a room (-1: house-wide structure)."""
        self.instances.append((CATEGORY_ID[category], room))
        return len(self.instances) - 1


def _span(a: float, b: float, v: float) -> tuple[int, int]:
    i0 = math.floor(a / v + 0.5)
    return i0, max(math.floor(b / v + 0.5), i0 + 1)


def _paint_part(mat, ins, part: fu.Part, steps, y_off, v, m, inst, y_max) -> None:
    x0, z0, x1, z1 = fu.turn_rect((part.box[0], part.box[2], part.box[3], part.box[5]), steps)
    (i0, i1), (k0, k1) = _span(x0, x1, v), _span(z0, z1, v)
    j0, j1 = _span(part.box[1] + y_off, part.box[4] + y_off, v)
    j1 = min(j1, y_max)
    if part.shape == "box":
        mat[i0:i1, j0:j1, k0:k1], ins[i0:i1, j0:j1, k0:k1] = m, inst
        return
    cx = ((np.arange(i0, i1) + 0.5) * v)[:, None, None]
    cy = ((np.arange(j0, j1) + 0.5) * v)[None, :, None]
    cz = ((np.arange(k0, k1) + 0.5) * v)[None, None, :]
    if part.shape == "cylinder":
        rx, rz = max((x1 - x0) / 2, 1e-6), max((z1 - z0) / 2, 1e-6)
        disc = ((cx - (x0 + x1) / 2) / rx) ** 2 + ((cz - (z0 + z1) / 2) / rz) ** 2 <= 1.0
        mask = np.broadcast_to(disc, (i1 - i0, j1 - j0, k1 - k0)).copy()
        seed_point = ((x0 + x1) / 2, (part.box[1] + part.box[4]) / 2 + y_off, (z0 + z1) / 2)
    else:
        balls = np.asarray(part.spheres)
        sx, sz = fu.turn_points(balls[:, 0], balls[:, 2], steps)
        sy = balls[:, 1] + y_off
        mask = np.zeros((i1 - i0, j1 - j0, k1 - k0), bool)
        for x, y, z, r in zip(sx, sy, sz, balls[:, 3]):
            mask |= (cx - x) ** 2 + (cy - y) ** 2 + (cz - z) ** 2 <= r * r
        seed_point = (float(sx[0]), float(sy[0]), float(sz[0]))
    if not mask.any():  # too small for the grid: keep one voxel so the part exists
        idx = [
            min(max(math.floor(c / v), lo), hi - 1) - lo
            for c, lo, hi in zip(seed_point, (i0, j0, k0), (i1, j1, k1))
        ]
        mask[tuple(idx)] = True
    mat[i0:i1, j0:j1, k0:k1][mask] = m
    ins[i0:i1, j0:j1, k0:k1][mask] = inst


def _door_box(axis: int, w0: int, w1: int):
    """Plan rectangle through a door's wall, given its extent (a0, a1) along the wall."""
    if axis == 0:
        return lambda a0, a1: (w0, a0, w1, a1)
    return lambda a0, a1: (a0, w0, a1, w1)


def generate_house(
    preset: str, seed: int, voxel_size: float = 0.1, version: int = GENERATOR_VERSION
) -> House:
    """Generate the house of a preset and seed with a generator version (GENERATOR_VERSIONS),
    voxelised at voxel_size metres (0.02–0.1)."""
    spec = _preset(preset)
    version = check_generator_version(version)
    if seed < 0:
        raise ValueError(f"seed must be non-negative, got {seed}")
    if not 0.02 <= voxel_size <= 0.1:
        raise ValueError(f"voxel_size must be in [0.02, 0.1] m, got {voxel_size}")
    rng = np.random.default_rng([version, spec.number, seed])
    programme = _programme(spec, rng)
    style = fp.STAIR_STYLES[version]
    for _ in range(_PLAN_ATTEMPTS):
        plan = fp.make_floorplan(programme, rng, style)
        layout = _furnish(plan, rng)
        if layout is not None:
            return _paint(plan, layout, preset, seed, float(voxel_size), rng, version)
    raise RuntimeError(f"could not furnish a {preset} house for seed {seed}")


def _paint(plan: FloorPlan, layout, preset: str, seed: int, v: float, rng, version: int) -> House:
    def q(n: int) -> int:  # plan decimetres to voxels
        return math.floor(n * DM / v + 0.5)

    t, h, F = q(2), round(STOREY_CLEAR / v), plan.storeys
    X, Z, Y = q(plan.width), q(plan.depth), F * (t + h) + t
    sf = [t + s * (t + h) for s in range(F)]
    sc = [f + h for f in sf]
    mat = np.zeros((X, Y, Z), np.uint16)
    ins = np.zeros((X, Y, Z), np.int32)
    tab = _Tables()

    def fill(rect, y0, y1, m, n) -> None:
        i0, k0, i1, k1 = (q(c) for c in rect)
        mat[i0:i1, y0:y1, k0:k1], ins[i0:i1, y0:y1, k0:k1] = m, n

    full = (0, 0, plan.width, plan.depth)
    floor_i = [tab.instance("floor", -1) for _ in range(F)]
    ceil_i = [tab.instance("ceiling", -1) for _ in range(F)]
    wall_i = [tab.instance("wall", -1) for _ in range(F)]
    ceil_m = [tab.material(_ceiling_finish(rng)) for _ in range(F)]
    base_m = tab.material(fu.Finish((0.5, 0.5, 0.5), TEXTURE_NOISE, 0.2))
    for j in range(F + 1):
        y0 = j * (t + h)
        fill(
            full,
            y0,
            y0 + t - 1,
            ceil_m[j - 1] if j > 0 else base_m,
            ceil_i[j - 1] if j > 0 else floor_i[0],
        )
        fill(
            full,
            y0 + t - 1,
            y0 + t,
            base_m if j < F else ceil_m[F - 1],
            floor_i[j] if j < F else ceil_i[F - 1],
        )
    for s in range(F):
        fill(full, sf[s], sc[s], tab.material(_wall_finish(rng)), wall_i[s])
    wall_m, floor_m = [], []
    for room in plan.rooms:
        s, (x0, z0, x1, z1) = room.storey, room.rect
        wall_m.append(tab.material(_wall_finish(rng)))
        floor_m.append(tab.material(_floor_finish(room.room_type, rng)))
        fill((x0 - 1, z0 - 1, x1 + 1, z1 + 1), sf[s], sc[s], wall_m[-1], wall_i[room.storey])
        fill(room.rect, sf[s], sc[s], 0, 0)
        fill(room.rect, sf[s] - 1, sf[s], floor_m[-1], floor_i[s])
    frame_i: dict[int, int] = {}
    for door in plan.doors:
        s = door.storey
        if s not in frame_i:
            frame_i[s] = tab.instance("door_frame", -1)
        fm = tab.material(fu.wood_finish(rng) if rng.random() < 0.6 else fu.white_finish(rng))
        (w0, w1), (d0, d1) = door.wall, door.span
        box = _door_box(door.axis, w0, w1)
        top, lintel = sf[s] + round(fp.DOOR_HEIGHT / v), sf[s] + round((fp.DOOR_HEIGHT + 0.1) / v)
        fill(box(d0 - 1, d0), sf[s], lintel, fm, frame_i[s])
        fill(box(d1, d1 + 1), sf[s], lintel, fm, frame_i[s])
        fill(box(d0 - 1, d1 + 1), top, lintel, fm, frame_i[s])
        fill(box(d0, d1), sf[s], top, 0, 0)
        fill(box(d0, d1), sf[s] - 1, sf[s], floor_m[door.rooms[0]], floor_i[s])
    for st in plan.stairs:
        s, lo, hi = st.lower, plan.halls[st.lower], plan.halls[st.lower + 1]
        sid, tread = tab.instance("stairs", -1), fu.wood_finish(rng)
        sm, tm = tab.material(fu.shade(tread, 0.7)), tab.material(tread)
        fill((st.x, st.z, st.x + fp.STAIR_LENGTH, st.z + st.width), sc[s], sf[s + 1], 0, 0)
        runs = fp.STAIR_STYLES[version].runs
        ends = np.cumsum(runs)
        for k in range(1, len(runs) + 1):
            rise = round(k * (t + h) / len(runs))  # 2.6 m over the treads: the top is flush
            tread_rect = (
                st.x + int(ends[k - 1]) - runs[k - 1],
                st.z,
                st.x + int(ends[k - 1]),
                st.z + st.width,
            )
            fill(tread_rect, sf[s], sf[s] + rise - 1, sm, sid)
            fill(tread_rect, sf[s] + rise - 1, sf[s] + rise, tm, sid)
        side = (st.z + st.width, st.z + st.width + 1)
        fill((st.x, side[0], st.x + fp.STAIR_LENGTH, side[1]), sf[s], sc[s], wall_m[lo], wall_i[s])
        fill(
            (st.x - 1, side[0], st.x + fp.STAIR_LENGTH, side[1]),
            sf[s + 1],
            sc[s + 1],
            wall_m[hi],
            wall_i[s + 1],
        )
        fill(
            (st.x - 1, st.z, st.x, st.z + st.width), sf[s + 1], sc[s + 1], wall_m[hi], wall_i[s + 1]
        )
    for r, placements in enumerate(layout):
        room = plan.rooms[r]
        for p in placements:
            _paint_item(mat, ins, tab, p, room, r, sf[room.storey] * v, sc[room.storey], v)
    rects = np.array([[q(c) for c in room.rect] for room in plan.rooms], np.int64)  # i0 k0 i1 k1
    mat, ins, rects = _symmetry(mat, ins, rects, int(rng.integers(8)))
    origin = np.array([-mat.shape[0] * v / 2, -t * v, -mat.shape[2] * v / 2])
    boxes = ndimage.find_objects(ins, max_label=len(tab.instances) - 1)
    bbox = np.zeros((len(tab.instances), 6), np.float32)
    for n, sl in enumerate(boxes, start=1):
        if sl is None:
            raise RuntimeError(f"instance {n} of {preset}-{seed} has no voxels")
        lo, hi = np.array([s.start for s in sl]), np.array([s.stop for s in sl])
        bbox[n] = np.concatenate([origin + lo * v, origin + hi * v])
    return House(
        seed=int(seed),
        preset=preset,
        voxel_size=v,
        origin=origin,
        material=mat,
        instance=ins,
        storey_floor=np.array(sf, np.int32),
        storey_ceiling=np.array(sc, np.int32),
        palette=np.array([f.rgb for f in tab.finishes], np.float32),
        texture=np.array([f.texture for f in tab.finishes], np.int8),
        texture_scale=np.array([f.scale for f in tab.finishes], np.float32),
        instance_category=np.array([c for c, _ in tab.instances], np.int32),
        instance_room=np.array([r for _, r in tab.instances], np.int32),
        instance_bbox=bbox,
        room_type=np.array([ROOM_TYPE_ID[room.room_type] for room in plan.rooms], np.int32),
        room_storey=np.array([room.storey for room in plan.rooms], np.int32),
        room_rect=(origin[[0, 2, 0, 2]] + rects * v).astype(np.float32),
        version=version,
    )


def _paint_item(mat, ins, tab: _Tables, p: Placement, room, r: int, floor_y, y_max, v) -> None:
    """Paint the models of a placed item, one instance per model and a material per part."""
    x, z = (room.rect[0] + p.x) * DM, (room.rect[1] + p.z) * DM
    step = (p.turn, p.item.width, p.item.depth, x, z)
    for e in p.item.elements:
        inst = tab.instance(e.model.category, r)
        for part in e.model.parts:
            m = tab.material(part.finish)
            _paint_part(
                mat, ins, part, [fu.element_step(e), step], floor_y + e.y, v, m, inst, y_max
            )


def _symmetry(mat, ins, rects, sym: int):
    """Mirror x (bit 0), mirror z (bit 1), swap x and z (bit 2) of the grids and room rects."""
    X, _, Z = mat.shape
    if sym & 1:
        mat, ins, rects[:, [0, 2]] = mat[::-1], ins[::-1], X - rects[:, [2, 0]]
    if sym & 2:
        mat, ins, rects[:, [1, 3]] = mat[:, :, ::-1], ins[:, :, ::-1], Z - rects[:, [3, 1]]
    if sym & 4:
        mat, ins, rects = mat.transpose(2, 1, 0), ins.transpose(2, 1, 0), rects[:, [1, 0, 3, 2]]
    return np.ascontiguousarray(mat), np.ascontiguousarray(ins), rects


def load_or_generate(
    cache_dir: str | os.PathLike,
    preset: str,
    seed: int,
    voxel_size: float = 0.1,
    version: int = GENERATOR_VERSION,
) -> House:
    """The cached house of (preset, seed) made by generator `version`, generated and saved
    first if its file is missing; an unreadable file or one made with other parameters raises
    HouseFileError."""
    _preset(preset)
    version = check_generator_version(version)
    path = house_path(cache_dir, preset, seed, version)
    if not path.exists():
        house = generate_house(preset, seed, voxel_size, version)
        save_house(house, path)
        return house
    house = load_house(path)
    if (
        house.preset != preset
        or house.seed != seed
        or house.version != version
        or not math.isclose(house.voxel_size, voxel_size)
    ):
        raise HouseFileError(
            f"{path}: holds {house.name} at {house.voxel_size} m voxels, "
            f"expected {preset}-{seed:06d} at {voxel_size} m"
        )
    return house
