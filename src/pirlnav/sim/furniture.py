"""Furniture: one builder per category returning the parts of one varied instance, and the
items (groups of models placed as one unit) that the floor plan places in rooms.

Model frame: metres; x along the width, y up from the floor, z along the depth. The back is at
z = 0 (against a wall) and the front faces +z.
"""

from __future__ import annotations

import colorsys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType
from typing import NamedTuple

import numpy as np

from .categories import (
    TEXTURE_FABRIC,
    TEXTURE_NOISE,
    TEXTURE_PLAIN,
    TEXTURE_STRIPES,
    TEXTURE_TILES,
    TEXTURE_WOOD,
)

Box = tuple[float, float, float, float, float, float]
Rect = tuple[float, float, float, float]
Step = tuple[int, float, float, float, float]
"""Quarter turns k of a w×d footprint about its min corner, then a shift (tx, tz)."""


class Finish(NamedTuple):
    """Surface of a part: RGB in [0, 1], texture kind (TEXTURE_*) and texture period (m)."""

    rgb: tuple[float, float, float]
    texture: int
    scale: float


@dataclass(frozen=True)
class Part:
    """One solid piece: a box, the vertical cylinder inscribed in it, or spheres clipped to it."""

    box: Box
    finish: Finish
    shape: str = "box"
    spheres: tuple[tuple[float, float, float, float], ...] = ()


@dataclass(frozen=True)
class Model:
    """One furniture instance: its category, size (width, height, depth) and parts."""

    category: str
    size: tuple[float, float, float]
    parts: tuple[Part, ...]


@dataclass(frozen=True)
class Element:
    """A model inside an item's frame: min corner (x, z) of its turned footprint, raised by y."""

    model: Model
    x: float
    z: float
    y: float = 0.0
    turn: int = 0
    open_sides: tuple[int, ...] = (0, 1, 3)
    """Item-frame sides (0 +z, 1 +x, 2 -z, 3 -x) from which a goal element must be reachable."""
    reach: Rect | None = None
    """Item-frame rectangle whose sides are checked instead of the element's own footprint."""


@dataclass(frozen=True)
class Item:
    """Furniture placed as one unit, back against a wall or free-standing in the room."""

    elements: tuple[Element, ...]
    width: float
    depth: float
    against_wall: bool = True
    required: bool = False
    bias: str = "random"
    """Placement preference: random, centred (on a wall / in the room), corner, facing."""


def turn_points(x, z, steps: Sequence[Step]):
    """Apply quarter-turn-and-shift steps to points (scalars or arrays)."""
    for k, w, d, tx, tz in steps:
        k %= 4
        if k == 1:
            x, z = z, w - x
        elif k == 2:
            x, z = w - x, d - z
        elif k == 3:
            x, z = d - z, x
        x, z = x + tx, z + tz
    return x, z


def turn_rect(rect: Rect, steps: Sequence[Step]) -> Rect:
    """Apply quarter-turn-and-shift steps to an axis-aligned rectangle (x0, z0, x1, z1)."""
    xa, za = turn_points(rect[0], rect[1], steps)
    xb, zb = turn_points(rect[2], rect[3], steps)
    return (min(xa, xb), min(za, zb), max(xa, xb), max(za, zb))


def element_step(e: Element) -> Step:
    """The step taking an element's model frame into its item's frame."""
    w, _, d = e.model.size
    return (e.turn, w, d, e.x, e.z)


def element_rect(e: Element) -> Rect:
    """Footprint of an element in its item's frame."""
    w, _, d = e.model.size
    return turn_rect((0.0, 0.0, w, d), [element_step(e)])


# --- finishes -------------------------------------------------------------------------------

_WOODS = (
    (0.72, 0.55, 0.36),
    (0.45, 0.29, 0.17),
    (0.56, 0.33, 0.20),
    (0.83, 0.76, 0.64),
    (0.28, 0.19, 0.12),
    (0.63, 0.47, 0.30),
)


def _u(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(rng.uniform(lo, hi))


def hsv(h: float, s: float, v: float) -> tuple[float, float, float]:
    """RGB of a hue (wrapped), saturation and value (clipped to [0, 1])."""
    r, g, b = colorsys.hsv_to_rgb(h % 1.0, min(max(s, 0.0), 1.0), min(max(v, 0.0), 1.0))
    return (r, g, b)


def tone(rng: np.random.Generator, h, s, v, texture: int = TEXTURE_PLAIN, scale=1.0) -> Finish:
    """A finish whose hue, saturation, value (and texture scale) are numbers or (lo, hi) ranges."""
    h, s, v, scale = (_u(rng, *x) if isinstance(x, tuple) else x for x in (h, s, v, scale))
    return Finish(hsv(h, s, v), texture, scale)


def shade(f: Finish, k: float) -> Finish:
    """The same finish, brightness scaled by k."""
    return Finish(tuple(min(1.0, c * k) for c in f.rgb), f.texture, f.scale)  # type: ignore[arg-type]


def wood_finish(rng: np.random.Generator) -> Finish:
    """A wood tone with grain."""
    base = _WOODS[int(rng.integers(len(_WOODS)))]
    return shade(Finish(base, TEXTURE_WOOD, _u(rng, 0.15, 0.4)), _u(rng, 0.85, 1.12))


def paint_finish(rng: np.random.Generator) -> Finish:
    """A painted surface: a muted or pastel colour."""
    return tone(rng, (0, 1), (0.05, 0.5), (0.35, 0.92))


def fabric_finish(rng: np.random.Generator, light: bool = False) -> Finish:
    """Upholstery or bedding."""
    v = _u(rng, 0.75, 0.97) if light else _u(rng, 0.25, 0.8)
    s = _u(rng, 0.0, 0.25) if light else _u(rng, 0.15, 0.7)
    return Finish(hsv(rng.random(), s, v), TEXTURE_FABRIC, _u(rng, 0.04, 0.1))


def white_finish(rng: np.random.Generator) -> Finish:
    """Ceramic or enamel white, slightly tinted."""
    return tone(rng, (0, 1), (0.0, 0.06), (0.88, 0.98))


def tile_finish(rng: np.random.Generator) -> Finish:
    """Floor or wall tiles."""
    return tone(rng, (0, 1), (0.0, 0.3), (0.45, 0.92), TEXTURE_TILES, (0.25, 0.6))


def _metal(rng: np.random.Generator) -> Finish:
    return tone(rng, 0.6, (0.0, 0.08), (0.5, 0.8), TEXTURE_NOISE, 0.05)


def _dark(rng: np.random.Generator) -> Finish:
    return tone(rng, 0.6, (0.0, 0.2), (0.04, 0.14))


def _body(rng: np.random.Generator) -> Finish:
    return wood_finish(rng) if rng.random() < 0.6 else paint_finish(rng)


def _hollow(x0, y0, z0, x1, y1, z1, t, bottom, f: Finish) -> list[Part]:
    """An open-topped tub: a bottom slab and four walls of thickness t."""
    return [
        Part((x0, y0, z0, x1, y0 + bottom, z1), f),
        Part((x0, y0, z0, x1, y1, z0 + t), f),
        Part((x0, y0, z1 - t, x1, y1, z1), f),
        Part((x0, y0, z0, x0 + t, y1, z1), f),
        Part((x1 - t, y0, z0, x1, y1, z1), f),
    ]


def _casework(rng, w, h, d, body, rows, cols, plinth=0.08, handle=0.04) -> list[Part]:
    """A box body with a grid of front panels (row height fractions bottom-up) and handles."""
    parts = [Part((0, 0, 0, w, plinth, d - 0.04), shade(body, 0.55))] if plinth else []
    parts.append(Part((0, plinth, 0, w, h, d - 0.02), body))
    front, knob = shade(body, _u(rng, 0.85, 1.15)), _metal(rng)
    ys = plinth + (h - plinth) * np.concatenate([[0.0], np.cumsum(rows) / np.sum(rows)])
    cw = w / cols
    for r in range(len(rows)):
        for c in range(cols):
            x0, x1, y0, y1 = c * cw, (c + 1) * cw, float(ys[r]), float(ys[r + 1])
            parts.append(Part((x0 + 0.01, y0 + 0.01, d - 0.02, x1 - 0.01, y1 - 0.01, d), front))
            hx = x1 - 0.08 if c % 2 == 0 and cols > 1 else (x0 + x1) / 2 - 0.02
            hy = (y0 + y1) / 2 if handle < 0.1 else y1 - 0.1 - handle
            parts.append(Part((hx, hy, d - 0.03, hx + 0.04, hy + handle, d), knob))
    return parts


# --- builders -------------------------------------------------------------------------------


def chair(rng: np.random.Generator) -> Model:
    """Seat, four legs and a backrest (solid or two posts and a rail)."""
    w, d, sh = _u(rng, 0.42, 0.52), _u(rng, 0.42, 0.52), _u(rng, 0.42, 0.48)
    st, leg, bt, top = _u(rng, 0.04, 0.07), _u(rng, 0.04, 0.06), _u(rng, 0.05, 0.08), 0.0
    top = sh + _u(rng, 0.38, 0.5)
    frame = _body(rng)
    seat = fabric_finish(rng) if rng.random() < 0.4 else frame
    parts = [
        Part((x, 0, z, x + leg, sh - st, z + leg), frame)
        for x in (0, w - leg)
        for z in (0, d - leg)
    ]
    parts.append(Part((0, sh - st, 0, w, sh, d), seat))
    if rng.random() < 0.5:
        parts.append(Part((0, sh, 0, w, top, bt), frame))
    else:
        parts += [
            Part((0, sh, 0, leg, top, bt), frame),
            Part((w - leg, sh, 0, w, top, bt), frame),
            Part((0, top - 0.14, 0, w, top, bt), frame),
        ]
    return Model("chair", (w, top, d), tuple(parts))


def bed(rng: np.random.Generator, max_width: float = 1.8) -> Model:
    """Frame, mattress, headboard, pillows, usually a blanket, sometimes a footboard."""
    single = max_width < 1.4 or rng.random() < 0.3
    w = _u(rng, 0.9, 1.0) if single else _u(rng, 1.4, max_width)
    d, fh, mt = _u(rng, 1.95, 2.1), _u(rng, 0.22, 0.32), _u(rng, 0.18, 0.25)
    hh, ht = _u(rng, 0.85, 1.2), _u(rng, 0.06, 0.1)
    frame = wood_finish(rng)
    head = frame if rng.random() < 0.6 else fabric_finish(rng)
    top = fh + mt
    parts = [
        Part((0, 0, 0, w, hh, ht), head),
        Part((0, 0, ht, w, fh, d), frame),
        Part((0.03, fh, ht + 0.02, w - 0.03, top, d - 0.03), fabric_finish(rng, light=True)),
    ]
    if rng.random() < 0.8:
        parts.append(
            Part((0, top - 0.08, ht + _u(rng, 0.45, 0.7), w, top + 0.04, d), fabric_finish(rng))
        )
    n = 1 if w < 1.2 else 2
    pw, pillow = (w - 0.16) / n, fabric_finish(rng, light=True)
    for i in range(n):
        x0, y1, z1 = 0.1 + i * pw, top + _u(rng, 0.1, 0.14), ht + _u(rng, 0.38, 0.48)
        parts.append(Part((x0, top, ht + 0.05, x0 + pw - 0.04, y1, z1), pillow))
    if rng.random() < 0.3:
        parts.append(Part((0, 0, d - 0.06, w, fh + 0.25, d), frame))
    return Model("bed", (w, hh, d), tuple(parts))


def plant(rng: np.random.Generator) -> Model:
    """A pot and an irregular foliage blob of spheres in several greens."""
    rp, ph, h, r = _u(rng, 0.12, 0.2), _u(rng, 0.22, 0.4), _u(rng, 0.7, 1.5), _u(rng, 0.22, 0.38)
    w = 2 * max(r, rp + 0.03) + 0.04
    c = w / 2
    pot = tone(rng, (0.02, 0.08), (0.4, 0.7), (0.45, 0.75), TEXTURE_NOISE, 0.05)
    if rng.random() < 0.4:
        pot = white_finish(rng) if rng.random() < 0.5 else _dark(rng)
    parts = [Part((c - rp, 0, c - rp, c + rp, ph, c + rp), pot, "cylinder")]
    if rng.random() < 0.5:
        parts.append(
            Part(
                (c - rp - 0.03, ph - 0.05, c - rp - 0.03, c + rp + 0.03, ph, c + rp + 0.03),
                shade(pot, 0.85),
                "cylinder",
            )
        )
    brown = Finish(hsv(0.08, 0.6, 0.3), TEXTURE_PLAIN, 1.0)
    parts.append(Part((c - 0.02, ph, c - 0.02, c + 0.02, ph + (h - ph) * 0.5, c + 0.02), brown))
    n = int(rng.integers(10, 19))
    if rng.random() < 0.35:  # tall, narrow plant: clusters stacked up a stem
        ys = np.linspace(ph + 0.2, h - 0.1, n) + rng.normal(0, 0.05, n)
        xs, zs = c + rng.normal(0, r * 0.3, n), c + rng.normal(0, r * 0.3, n)
    else:
        yc, ry = ph + (h - ph) * _u(rng, 0.5, 0.65), (h - ph) * 0.35
        ys = yc + rng.uniform(-ry, ry, n)
        xs, zs = c + rng.normal(0, r * 0.45, n), c + rng.normal(0, r * 0.45, n)
    radii = rng.uniform(0.07, 0.16, n)
    k = int(rng.integers(2, 5))
    group = rng.integers(0, k, n)
    h0 = _u(rng, 0.22, 0.4)
    for g in range(k):
        sel = np.flatnonzero(group == g)
        if len(sel) == 0:
            continue
        green = tone(
            rng, (h0 - 0.05, h0 + 0.05), (0.4, 0.85), (0.22, 0.6), TEXTURE_NOISE, (0.03, 0.08)
        )
        balls = tuple((float(xs[i]), float(ys[i]), float(zs[i]), float(radii[i])) for i in sel)
        parts.append(Part((0, ph, 0, w, h, w), green, "spheres", balls))
    return Model("plant", (w, h, w), tuple(parts))


def toilet(rng: np.random.Generator) -> Model:
    """Rounded bowl on a pedestal, a seat and a tank at the back, white or light."""
    bw = _u(rng, 0.36, 0.42)
    w, d, bh = bw + _u(rng, 0.0, 0.06), _u(rng, 0.62, 0.72), _u(rng, 0.38, 0.42)
    td, th = _u(rng, 0.16, 0.22), _u(rng, 0.72, 0.85)
    white, c = white_finish(rng), w / 2
    seat = white if rng.random() < 0.7 else paint_finish(rng)
    parts = (
        Part((c - 0.12, 0, td - 0.02, c + 0.12, bh - 0.12, d - 0.18), white),
        Part((c - bw / 2, bh - 0.18, td - 0.04, c + bw / 2, bh, d), white, "cylinder"),
        Part((0, bh - 0.06, 0, w, th, td), white),
        Part((c - bw / 2, bh, td, c + bw / 2, bh + 0.03, d), seat, "cylinder"),
        Part((0, th, 0, w, th + 0.03, td), shade(white, 0.94)),
    )
    return Model("toilet", (w, th + 0.03, d), parts)


def tv_monitor(rng: np.random.Generator, width: tuple[float, float] = (0.8, 1.4)) -> Model:
    """A thin dark panel with a bright bluish screen face, on a foot and neck."""
    sw = _u(rng, *width)
    sh, pt, bz = sw * _u(rng, 0.55, 0.62), _u(rng, 0.05, 0.08), 0.1  # bezel: one voxel at 0.1 m
    d, bw, neck = _u(rng, 0.18, 0.25), sw * _u(rng, 0.25, 0.4), _u(rng, 0.06, 0.14)
    dark = _dark(rng)
    screen = tone(rng, (0.52, 0.66), (0.25, 0.7), (0.75, 1.0), TEXTURE_NOISE, (0.03, 0.08))
    zp, y0 = d / 2 - pt / 2, 0.03 + neck
    parts = (
        Part((sw / 2 - bw / 2, 0, 0, sw / 2 + bw / 2, 0.03, d), dark),
        Part((sw / 2 - 0.03, 0.03, zp - 0.04, sw / 2 + 0.03, y0 + 0.2 * sh, zp), dark),
        Part((0.2 * sw, y0 + 0.15 * sh, zp - 0.04, 0.8 * sw, y0 + 0.85 * sh, zp), dark),
        Part((0, y0, zp, sw, y0 + sh, zp + pt), dark),
        Part((bz, y0 + bz, zp + pt / 2, sw - bz, y0 + sh - bz, zp + pt), screen),
    )
    return Model("tv_monitor", (sw, y0 + sh, d), parts)


def _seating(rng: np.random.Generator, category: str, seats: int) -> Model:
    """Base, backrest, two arms and one cushion per seat, in fabric."""
    sw, aw = _u(rng, 0.55, 0.7), _u(rng, 0.12, 0.22)
    w, d, sh = seats * sw + 2 * aw, _u(rng, 0.8, 0.95), _u(rng, 0.4, 0.46)
    bh, bt, ah, lh = _u(rng, 0.75, 0.92), _u(rng, 0.15, 0.25), _u(rng, 0.55, 0.68), _u(rng, 0, 0.09)
    fab = fabric_finish(rng)
    cushion = shade(fab, _u(rng, 0.85, 1.15))
    parts = []
    if lh > 0.04:
        legs = shade(wood_finish(rng), 0.6)
        parts += [
            Part((x, 0, z, x + 0.05, lh, z + 0.05), legs)
            for x in (0.02, w - 0.07)
            for z in (0.02, d - 0.07)
        ]
    else:
        lh = 0.0
    parts += [
        Part((0, lh, 0, w, sh - 0.12, d), fab),
        Part((0, lh, 0, w, bh, bt), fab),
        Part((0, lh, 0, aw, ah, d), fab),
        Part((w - aw, lh, 0, w, ah, d), fab),
    ]
    back_cushions = rng.random() < 0.5
    for i in range(seats):
        x0, x1 = aw + i * sw, aw + (i + 1) * sw
        parts.append(Part((x0 + 0.01, sh - 0.12, bt, x1 - 0.01, sh, d - 0.02), cushion))
        if back_cushions:
            parts.append(Part((x0 + 0.02, sh, bt, x1 - 0.02, bh - 0.08, bt + 0.12), cushion))
    return Model(category, (w, bh, d), tuple(parts))


def sofa(rng: np.random.Generator) -> Model:
    """A two- to four-seat sofa."""
    return _seating(rng, "sofa", int(rng.choice([2, 3, 4], p=[0.45, 0.45, 0.1])))


def armchair(rng: np.random.Generator) -> Model:
    """A one-seat sofa: the confusable distractor."""
    return _seating(rng, "armchair", 1)


def table(rng: np.random.Generator, kind: str = "dining") -> Model:
    """Top and legs; dining, kitchen or low coffee table; dining tables may be round."""
    if kind == "coffee":
        w, d, h = _u(rng, 0.8, 1.2), _u(rng, 0.5, 0.7), _u(rng, 0.38, 0.48)
    else:
        w = _u(rng, 1.2, 1.8) if kind == "dining" else _u(rng, 0.8, 1.2)
        d, h = _u(rng, 0.75, 1.0), _u(rng, 0.72, 0.78)
    top = wood_finish(rng) if rng.random() < 0.75 else paint_finish(rng)
    legs = top if rng.random() < 0.6 else (_metal(rng) if rng.random() < 0.5 else _dark(rng))
    tt, lg, ins = _u(rng, 0.04, 0.06), _u(rng, 0.05, 0.08), _u(rng, 0.02, 0.08)
    if kind != "coffee" and rng.random() < 0.2:
        parts = [
            Part((0, h - tt, 0, w, h, d), top, "cylinder"),
            Part((w / 2 - 0.06, 0, d / 2 - 0.06, w / 2 + 0.06, h - tt, d / 2 + 0.06), legs),
            Part(
                (w / 2 - 0.25, 0, d / 2 - 0.25, w / 2 + 0.25, 0.04, d / 2 + 0.25), legs, "cylinder"
            ),
        ]
    else:
        parts = [
            Part((x, 0, z, x + lg, h - tt, z + lg), legs)
            for x in (ins, w - ins - lg)
            for z in (ins, d - ins - lg)
        ]
        parts.append(Part((0, h - tt, 0, w, h, d), top))
        if kind == "coffee" and rng.random() < 0.5:
            parts.append(Part((ins, 0.1, ins, w - ins, 0.13, d - ins), top))
    return Model("table", (w, h, d), tuple(parts))


def cabinet(
    rng: np.random.Generator, width=(0.6, 1.2), height=(0.5, 1.0), depth=(0.38, 0.5)
) -> Model:
    """A box body with doors and knobs."""
    w, h, d = _u(rng, *width), _u(rng, *height), _u(rng, *depth)
    parts = _casework(rng, w, h, d, _body(rng), [1.0], max(1, round(w / 0.45)))
    return Model("cabinet", (w, h, d), tuple(parts))


def nightstand(rng: np.random.Generator) -> Model:
    """A small bedside box with one or two drawers."""
    w, h, d = _u(rng, 0.4, 0.55), _u(rng, 0.45, 0.62), _u(rng, 0.35, 0.45)
    rows = [1.0] * int(rng.integers(1, 3))
    parts = _casework(rng, w, h, d, _body(rng), rows, 1, plinth=0.05)
    return Model("nightstand", (w, h, d), tuple(parts))


def wardrobe(rng: np.random.Generator) -> Model:
    """A tall box with two or three full-height doors and bar handles."""
    w, h, d = _u(rng, 0.9, 1.8), _u(rng, 1.9, 2.2), _u(rng, 0.55, 0.65)
    body = _body(rng)
    parts = _casework(rng, w, h - 0.05, d, body, [1.0], 2 if w < 1.3 else 3, 0.06, 0.35)
    parts.append(Part((0, h - 0.05, 0, w, h, d), shade(body, 0.8)))
    return Model("wardrobe", (w, h, d), tuple(parts))


def fridge(rng: np.random.Generator) -> Model:
    """A tall white, steel or black box split into fridge and freezer doors."""
    w, h, d = _u(rng, 0.6, 0.8), _u(rng, 1.7, 1.95), _u(rng, 0.62, 0.7)
    u = rng.random()
    body = white_finish(rng) if u < 0.5 else (_metal(rng) if u < 0.85 else _dark(rng))
    split = _u(rng, 0.3, 0.4)
    rows = [split, 1 - split] if rng.random() < 0.7 else [1 - split, split]
    return Model("fridge", (w, h, d), tuple(_casework(rng, w, h, d, body, rows, 1, 0.03, 0.3)))


def desk(rng: np.random.Generator) -> Model:
    """A top on two legs at one end and a drawer pedestal at the other."""
    w, d, h = _u(rng, 1.0, 1.6), _u(rng, 0.6, 0.75), _u(rng, 0.72, 0.76)
    f, tt, pw = _body(rng), 0.04, _u(rng, 0.35, 0.45)
    left = rng.random() < 0.5
    px = 0.0 if left else w - pw
    lx = w - 0.06 if left else 0.01
    ped = _casework(rng, pw, h - tt, d, f, [1.0] * int(rng.integers(2, 4)), 1, 0.04)
    parts = [
        Part((b[0] + px, b[1], b[2], b[3] + px, b[4], b[5]), p.finish) for p in ped for b in [p.box]
    ]
    parts += [
        Part((lx, 0, 0.02, lx + 0.05, h - tt, 0.07), f),
        Part((lx, 0, d - 0.07, lx + 0.05, h - tt, d - 0.02), f),
        Part((0, h - tt, 0, w, h, d), f),
    ]
    if rng.random() < 0.5:
        parts.append(Part((min(lx, px + pw), 0.3, 0.02, max(lx + 0.05, px), h - tt, 0.05), f))
    return Model("desk", (w, h, d), tuple(parts))


def sink(rng: np.random.Generator, kind: str = "bathroom") -> Model:
    """A basin with a faucet, on a vanity cabinet or (bathrooms) a pedestal."""
    basin = _metal(rng) if kind == "kitchen" and rng.random() < 0.6 else white_finish(rng)
    metal = _metal(rng)
    if kind == "bathroom" and rng.random() < 0.4:
        w, d, h = _u(rng, 0.5, 0.65), _u(rng, 0.42, 0.5), _u(rng, 0.8, 0.88)
        c, e = w / 2, d / 2
        parts = [Part((c - 0.09, 0, e - 0.12, c + 0.09, h - 0.16, e + 0.06), basin, "cylinder")]
    else:
        w, d, h = _u(rng, 0.55, 0.9), _u(rng, 0.45, 0.6), _u(rng, 0.82, 0.9)
        parts = _casework(rng, w, h - 0.16, d, _body(rng), [1.0], max(1, round(w / 0.45)))
    parts += _hollow(0, h - 0.16, 0, w, h, d, 0.06, 0.05, basin)
    c = w / 2
    parts += [
        Part((c - 0.025, h, 0.01, c + 0.025, h + 0.2, 0.06), metal),
        Part((c - 0.025, h + 0.15, 0.01, c + 0.025, h + 0.2, 0.16), metal),
    ]
    return Model("sink", (w, h + 0.2, d), tuple(parts))


def bathtub(rng: np.random.Generator) -> Model:
    """A long white tub with a faucet at one end."""
    w, d, h, t = _u(rng, 1.5, 1.75), _u(rng, 0.7, 0.8), _u(rng, 0.5, 0.6), _u(rng, 0.07, 0.1)
    parts = _hollow(0, 0, 0, w, h, d, t, 0.12, white_finish(rng))
    metal, x = _metal(rng), (0.15 if rng.random() < 0.5 else w - 0.2)
    parts += [
        Part((x, h, 0.01, x + 0.05, h + 0.15, 0.06), metal),
        Part((x, h + 0.1, 0.01, x + 0.05, h + 0.15, 0.18), metal),
    ]
    return Model("bathtub", (w, h + 0.15, d), tuple(parts))


def counter(rng: np.random.Generator, width: float | None = None) -> Model:
    """Kitchen base cabinets under a stone top, sometimes with a hob."""
    w = width if width is not None else _u(rng, 1.2, 2.4)
    h, d = _u(rng, 0.88, 0.92), _u(rng, 0.58, 0.65)
    body = _body(rng)
    parts = _casework(rng, w, h - 0.04, d - 0.03, body, [1.0], max(1, round(w / 0.6)))
    stone = tone(rng, (0, 1), (0.0, 0.2), (0.15, 0.9), TEXTURE_NOISE, (0.04, 0.1))
    parts.append(Part((0, h - 0.04, 0, w, h, d), stone))
    top = h
    if w >= 0.8 and rng.random() < 0.4:
        c = _u(rng, 0.35, w - 0.35)
        parts.append(Part((c - 0.3, h, 0.08, c + 0.3, h + 0.02, 0.52), _dark(rng)))
        top = h + 0.02
    return Model("counter", (w, top, d), tuple(parts))


def shelf(rng: np.random.Generator) -> Model:
    """An open bookcase: sides, back, boards and rows of striped book blocks."""
    w, h, d = _u(rng, 0.7, 1.2), _u(rng, 1.4, 2.0), _u(rng, 0.28, 0.4)
    f, t = _body(rng), 0.04
    parts = [
        Part((0, 0, 0, t, h, d), f),
        Part((w - t, 0, 0, w, h, d), f),
        Part((0, 0, 0, w, h, 0.03), f),
    ]
    n = int(rng.integers(4, 7))
    ys = np.linspace(0, h - t, n)
    for i, y in enumerate(ys):
        parts.append(Part((t, float(y), 0, w - t, float(y) + t, d), f))
        if i == n - 1 or rng.random() < 0.2:
            continue
        gap, x = float(ys[1] - ys[0]) - t, t + _u(rng, 0.0, 0.1)
        while x < w - t - 0.12:
            bw = min(_u(rng, 0.1, 0.35), w - t - x)
            bh = _u(rng, 0.12, max(0.13, min(0.32, gap - 0.03)))
            books = tone(rng, (0, 1), (0.3, 0.8), (0.3, 0.85), TEXTURE_STRIPES, (0.03, 0.06))
            parts.append(Part((x, float(y) + t, 0.03, x + bw, float(y) + t + bh, d - 0.04), books))
            x += bw + (_u(rng, 0.05, 0.25) if rng.random() < 0.4 else 0.0)
    return Model("shelf", (w, h, d), tuple(parts))


def lamp(rng: np.random.Generator, kind: str = "floor") -> Model:
    """A round base, a pole and a bright cylindrical shade (floor or table lamp)."""
    lo, hi = (
        ((1.4, 0.12, 0.15, 0.25), (1.75, 0.18, 0.22, 0.35))
        if kind == "floor"
        else ((0.35, 0.06, 0.1, 0.15), (0.5, 0.09, 0.15, 0.22))
    )
    h, br, sr, shh = (float(x) for x in rng.uniform(lo, hi))
    w = 2 * max(br, sr)
    c, metal = w / 2, (_metal(rng) if rng.random() < 0.6 else _dark(rng))
    light = tone(rng, (0.08, 0.15), (0.1, 0.45), (0.85, 1.0), TEXTURE_FABRIC, 0.05)
    parts = (
        Part((c - br, 0, c - br, c + br, 0.04, c + br), metal, "cylinder"),
        Part((c - 0.02, 0.04, c - 0.02, c + 0.02, h - shh, c + 0.02), metal),
        Part((c - sr, h - shh, c - sr, c + sr, h, c + sr), light, "cylinder"),
    )
    return Model("lamp", (w, h, w), parts)


_ALL = (
    chair,
    bed,
    plant,
    toilet,
    tv_monitor,
    sofa,
    table,
    cabinet,
    sink,
    bathtub,
    counter,
    armchair,
    shelf,
    lamp,
    nightstand,
    wardrobe,
    fridge,
    desk,
)
BUILDERS: Mapping[str, Callable[..., Model]] = MappingProxyType({f.__name__: f for f in _ALL})
"""Category name -> builder(rng, ...) of one instance."""
