"""Layered top-down maps that the frontier-exploration expert builds from what it observes.

Frame: the episode-start frame of the GPS sensor, x forward and y right, cell (i, j) covering
`[(i - size/2) * cell, (i - size/2 + 1) * cell)` forward and the same with j to the right.
Heights are centimetres relative to the start elevation (int16, `UNKNOWN` where never seen).

A house may have several floors over the same footprint, so every map has `layers` slots:
slot s holds floor `s - layers // 2` relative to the start floor, whose walking plane is
expected near `floor_spacing` metres per floor (a prior, not a house fact), and takes every
observed point within +-`band` m of that plane. Neighbouring bands overlap by a few stair
treads, so a flight of stairs is known in both slots and joins them (the planner's portals).

Per cell and slot:
- `height`/`low`: highest and lowest observed surface point (the walking surface is the
  highest; a spread > climb means a vertical face, i.e. an obstacle);
- `flags`: BLOCKED (an obstacle: spread or a step up > climb from a neighbour, or a bump),
  BUMP (a forward step stopped there), IGNORE (no longer a frontier: probed, or the agent got
  stuck going there), NEAR_GOAL (within the stop radius of a seen goal cell), BAD_TARGET (a
  goal target rejected: the goal was not in view from there), GUESSED (with `weak`
  guesses only: the height was inferred, not seen; the first point seen there replaces it);
- `clear2`: squared distance in cells to the nearest BLOCKED cell, capped;
- `sem`: bit c set where a point of goal category c was seen (a task-agnostic semantic map).

Which points count: depth points up to 5 cm above the camera (a point seen from below is an
underside, a ceiling, never something to walk on), and below a slot's floor plane only those
the semantic sensor labels stairs (anything else there, e.g. the walls of the storey below
seen from the stairs, lies under that floor). Neighbouring floor-level points of the image
are joined by floor, as is the floor between the feet and the lowest visible floor row
(the camera cannot see the floor within ~1 m); the agent's own cell is at its elevation.

Options of `integrate_kernel`, all off by default (the FE expert's `stairs` style sets them):
a tilted camera (`pitch`), slots that share what they know of a flight's walls (`share`),
and inferred floor that what is seen replaces (`weak`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

UNKNOWN = -32768
BLOCKED, BUMP, IGNORE, NEAR_GOAL, BAD_TARGET, GUESSED = 1, 2, 4, 8, 16, 32


@dataclass(frozen=True)
class MapSpec:
    """Geometry and thresholds of the maps (lengths in metres unless named otherwise)."""

    cell: float = 0.1
    """Cell edge."""
    size: int = 330
    """Cells per side (the map spans size * cell metres, centred on the start)."""
    layers: int = 3
    """Floor slots: the start floor and one below and above it."""
    floor_spacing: float = 2.6
    """Expected height between floors (prior used to tell floors apart)."""
    band: float = 1.5
    """Half height of a slot's band of points around its floor plane."""
    climb: float = 0.25
    """Largest height step between neighbouring walkable cells (the body's climb + 5 cm)."""
    camera_height: float = 0.88
    """Camera above the feet."""
    inflate: float = 0.23
    """Cells whose centre is this close to an obstacle cell are unsafe (body radius + cell/2)."""
    clear_cap: int = 4
    """Clearance is tracked up to this many cells."""
    stop_radius: float = 0.8
    """Goal targets are free cells this close to a seen goal cell."""
    fill_gap: float = 1.0
    """Floor points of neighbouring pixels at most this far apart are joined by floor."""

    @property
    def inflate2(self) -> int:
        """Squared cell distance within which a cell is inflated."""
        return int(math.floor((self.inflate / self.cell) ** 2))

    @property
    def stop_cells(self) -> int:
        """Stop radius in cells."""
        return int(math.floor(self.stop_radius / self.cell))


class LayeredMaps:
    """Per-environment layered height, obstacle and semantic maps (see the module docstring)."""

    def __init__(self, num_envs: int, spec: MapSpec):
        self.spec = spec
        shape = (num_envs, spec.layers, spec.size, spec.size)
        self.height = np.full(shape, UNKNOWN, np.int16)
        self.low = np.full(shape, UNKNOWN, np.int16)
        self.flags = np.zeros(shape, np.uint8)
        self.clear2 = np.full(shape, spec.clear_cap**2, np.uint8)
        self.sem = np.zeros(shape, np.uint8)
        self.goal_cells = np.zeros(num_envs, np.int64)
        """Seen cells of each env's goal category (0: the goal has not been seen)."""

    def reset(self, envs: np.ndarray) -> None:
        """Forget everything about these environments."""
        e = np.asarray(envs, np.int64).reshape(-1)
        self.height[e] = UNKNOWN
        self.low[e] = UNKNOWN
        self.flags[e] = 0
        self.clear2[e] = self.spec.clear_cap**2
        self.sem[e] = 0
        self.goal_cells[e] = 0


@nb.njit(cache=True, inline="always")
def _put(height, low, e, s, i, j, h):
    """Record a surface point of height h (cm) in cell (s, i, j); True if the cell changed."""
    old = height[e, s, i, j]
    if old == UNKNOWN:
        height[e, s, i, j] = h
        low[e, s, i, j] = h
        return True
    changed = False
    if h > old:
        height[e, s, i, j] = h
        changed = True
    if h < low[e, s, i, j]:
        low[e, s, i, j] = h
        changed = True
    return changed


@nb.njit(cache=True, inline="always")
def _grow(box, s, i, j):
    """Extend slot s's dirty box [imin, imax, jmin, jmax] by cell (i, j)."""
    if i < box[s, 0]:
        box[s, 0] = i
    if i > box[s, 1]:
        box[s, 1] = i
    if j < box[s, 2]:
        box[s, 2] = j
    if j > box[s, 3]:
        box[s, 3] = j


@nb.njit(cache=True)
def _put_all(
    height, low, box, e, i, j, h, stairs, bases, band, size, only_unknown, flags=None, guess=0
):
    """Record a point in every slot whose band holds it.

    Below a slot's floor plane only stairs belong to it: anything else there (the walls of
    the storey below, seen from the stairs) is under that floor. `guess` (weak guesses, with
    `flags`): 0 off; 1 an inferred point, recorded where unknown only and flagged GUESSED;
    2 a seen point, which replaces a GUESSED height.
    """
    if i < 0 or j < 0 or i >= size or j >= size:
        return
    for s in range(bases.shape[0]):
        if abs(h - bases[s]) <= band and (stairs or h >= bases[s] - 10):
            if (only_unknown or guess == 1) and height[e, s, i, j] != UNKNOWN:
                continue
            if guess == 1:
                flags[e, s, i, j] |= GUESSED
            elif guess == 2 and (flags[e, s, i, j] & GUESSED):
                flags[e, s, i, j] &= ~np.uint8(GUESSED)
                height[e, s, i, j] = UNKNOWN
            if _put(height, low, e, s, i, j, h):
                _grow(box, s, i, j)


@nb.njit(cache=True)
def _fill_segment(
    height,
    low,
    box,
    e,
    x0,
    y0,
    x1,
    y1,
    h,
    stairs,
    bases,
    band,
    cell,
    size,
    half,
    only_unknown,
    flags=None,
    guess=0,
):
    """Record height h along the planar segment (x0, y0)-(x1, y1) (metres, map frame)."""
    n = int(math.ceil(math.hypot(x1 - x0, y1 - y0) / (0.5 * cell))) + 1
    for k in range(n + 1):
        t = k / n
        i = int(math.floor((x0 + t * (x1 - x0)) / cell)) + half
        j = int(math.floor((y0 + t * (y1 - y0)) / cell)) + half
        _put_all(
            height, low, box, e, i, j, h, stairs, bases, band, size, only_unknown, flags, guess
        )


@nb.njit(cache=True, parallel=True)
def integrate_kernel(
    depth,
    cats,
    gps,
    compass,
    foot,
    goal,
    bump_xy,
    has_bump,
    stairs_id,
    height,
    low,
    flags,
    clear2,
    sem,
    goal_cells,
    focal,
    depth_min,
    depth_max,
    normalized,
    cam_h,
    cell,
    floor_spacing,
    band,
    climb,
    clear_cap,
    stop_cells,
    fill_gap,
    body_radius,
    out_goal_pixels,
    out_new_goal,
    pitch=None,
    share=False,
    weak=False,
):
    """Fold one batch of observations into the maps (see the module docstring).

    `pitch` (N,) is each camera's tilt in radians (> 0 looks up); None: level cameras.
    `share`: the slots share what they know of a flight of stairs: a cell of a slot whose
    surface lies in the band of the slot above too is an obstacle where that slot has one
    (`_derive`), and from a flight what stands above the feet within 2 m is kept in every
    slot, below its floor plane too. `weak`: the floor inferred between points, at the feet
    and under the body is a guess (GUESSED) that never changes a seen cell and that the first
    point seen there replaces (without it, a guess merged with the treads seen later makes a
    cell of a flight an obstacle).
    """
    n_env, H, W = depth.shape[0], depth.shape[1], depth.shape[2]
    L, size = height.shape[1], height.shape[2]
    half = size // 2
    band_cm = int(round(band * 100.0))
    cap_h = int(round(cam_h * 100.0)) + 5
    sem_lo, sem_hi = -30, int(round((floor_spacing - 0.3) * 100.0))
    fill_cm = 3
    climb_cm = int(round(climb * 100.0))
    seen, guessed = (2, 1) if weak else (0, 0)
    for e in nb.prange(n_env):  # envs touch only their own maps: one thread each, same result
        px = np.empty((H, W))
        py = np.empty((H, W))
        ph = np.empty((H, W), np.int32)
        ok = np.empty((H, W), np.bool_)
        box = np.empty((L, 4), np.int64)
        bases = np.empty(L, np.int64)
        new_goal = np.empty((H * W, 3), np.int64)
        th = float(compass[e])
        ct, st = math.cos(th), math.sin(th)
        cp, sp = 1.0, 0.0
        if pitch is not None:
            cp, sp = math.cos(pitch[e]), math.sin(pitch[e])
        gx, gy = float(gps[e, 0]), float(gps[e, 1])
        foot_cm = int(round(foot[e] * 100.0))
        on_flight = True
        for s in range(L):
            bases[s] = int(round((s - L // 2) * floor_spacing * 100.0))
            if abs(foot_cm - bases[s]) <= 5:
                on_flight = False
            box[s, 0], box[s, 1], box[s, 2], box[s, 3] = size, -1, size, -1
        n_new = 0
        goal_px = 0
        g = goal[e]
        near2 = ((stop_cells + 4) * cell) ** 2
        for r in range(H):
            v = (0.5 * H - r - 0.5) / focal
            for c in range(W):
                d = depth[e, r, c]
                ok[r, c] = False
                # Out of range either way (nearer than depth_min: where, is unknown).
                if normalized:
                    if d >= 1.0 - 1e-6 or d <= 1e-6:
                        continue
                    z = depth_min + (depth_max - depth_min) * d
                else:
                    if d >= depth_max - 1e-6 or d <= depth_min + 1e-6:
                        continue
                    z = d
                u = (c + 0.5 - 0.5 * W) / focal
                # A tilted ray runs `ahead` forward and `rise` up per unit of z-depth (1 and
                # v exactly for a level camera: the same arithmetic as without a tilt).
                ahead, rise = cp - v * sp, sp + v * cp
                zf, uf = z * ahead, u / ahead
                x = gx + zf * (ct + uf * st)
                y = gy + zf * (-st + uf * ct)
                h = int(round((foot[e] + cam_h + z * rise) * 100.0))
                px[r, c], py[r, c], ph[r, c] = x, y, h
                i = int(math.floor(x / cell)) + half
                j = int(math.floor(y / cell)) + half
                k = cats[e, r, c]
                if 0 <= k < 6 and 0 <= i < size and 0 <= j < size:
                    for s in range(L):
                        rel = h - bases[s]
                        if sem_lo <= rel <= sem_hi:
                            bit = np.uint8(1 << k)
                            if k == g and (sem[e, s, i, j] & bit) == 0:
                                new_goal[n_new, 0], new_goal[n_new, 1] = s, i
                                new_goal[n_new, 2] = j
                                n_new += 1
                            sem[e, s, i, j] |= bit
                    if k == g and (x - gx) ** 2 + (y - gy) ** 2 <= near2:
                        goal_px += 1
                if h - foot_cm <= cap_h:
                    ok[r, c] = True
                    # On a flight, what stands within the body's height above the feet nearby
                    # is the stairwell's (its side walls), in every slot: below a slot's floor
                    # plane too, where it would else be dropped and the walls be unknown.
                    wall = (
                        share
                        and on_flight
                        and h - foot_cm > climb_cm
                        and (x - gx) ** 2 + (y - gy) ** 2 <= 4.0
                    )
                    _put_all(
                        height,
                        low,
                        box,
                        e,
                        i,
                        j,
                        h,
                        k == stairs_id or wall,
                        bases,
                        band_cm,
                        size,
                        False,
                        flags,
                        seen,
                    )
        # Join floor-level points of neighbouring pixels: far floor rows are sparser than cells.
        for r in range(H):
            for c in range(W):
                if not ok[r, c] or abs(ph[r, c] - foot_cm) > fill_cm:
                    continue
                for dr, dc in ((1, 0), (0, 1)):
                    r2, c2 = r + dr, c + dc
                    if r2 >= H or c2 >= W or not ok[r2, c2]:
                        continue
                    if abs(ph[r2, c2] - ph[r, c]) > fill_cm:
                        continue
                    gap = math.hypot(px[r2, c2] - px[r, c], py[r2, c2] - py[r, c])
                    if cell < gap <= fill_gap:
                        st_ = cats[e, r, c] == stairs_id or cats[e, r2, c2] == stairs_id
                        _fill_segment(
                            height,
                            low,
                            box,
                            e,
                            px[r, c],
                            py[r, c],
                            px[r2, c2],
                            py[r2, c2],
                            ph[r, c],
                            st_,
                            bases,
                            band_cm,
                            cell,
                            size,
                            half,
                            False,
                            flags,
                            guessed,
                        )
        # The floor between the feet and the lowest visible floor row, where still unknown.
        for c in range(W):
            r = H - 1
            if ok[r, c] and abs(ph[r, c] - foot_cm) <= fill_cm:
                _fill_segment(
                    height,
                    low,
                    box,
                    e,
                    gx,
                    gy,
                    px[r, c],
                    py[r, c],
                    foot_cm,
                    cats[e, r, c] == stairs_id,
                    bases,
                    band_cm,
                    cell,
                    size,
                    half,
                    True,
                    flags,
                    guessed,
                )
        # The agent's own cell is at its (known) elevation, and so is the rest of the body's
        # disc where still unknown (on stairs that guess may be a tread off; seeing corrects it).
        i0 = int(math.floor(gx / cell)) + half
        j0 = int(math.floor(gy / cell)) + half
        if 0 <= i0 < size and 0 <= j0 < size:
            for s in range(L):
                if abs(foot_cm - bases[s]) <= band_cm:
                    height[e, s, i0, j0] = foot_cm
                    low[e, s, i0, j0] = foot_cm
                    if weak:
                        flags[e, s, i0, j0] &= ~np.uint8(GUESSED)
                    _grow(box, s, i0, j0)
        rc = int(math.ceil(body_radius / cell))
        for di in range(-rc, rc + 1):
            for dj in range(-rc, rc + 1):
                x, y = gx + di * cell, gy + dj * cell
                if di * di + dj * dj <= (body_radius / cell) ** 2 + 0.5:
                    i = int(math.floor(x / cell)) + half
                    j = int(math.floor(y / cell)) + half
                    _put_all(
                        height,
                        low,
                        box,
                        e,
                        i,
                        j,
                        foot_cm,
                        True,
                        bases,
                        band_cm,
                        size,
                        True,
                        flags,
                        guessed,
                    )
        if has_bump[e]:
            for k in range(bump_xy.shape[1]):
                i = int(math.floor(bump_xy[e, k, 0] / cell)) + half
                j = int(math.floor(bump_xy[e, k, 1] / cell)) + half
                if 0 <= i < size and 0 <= j < size:
                    s = _slot_of(foot[e], floor_spacing, L)
                    flags[e, s, i, j] |= BUMP
                    _grow(box, s, i, j)
        if share:  # from the top slot down, each slot's box grown by the one above it
            for s in range(L - 1, -1, -1):
                if s + 1 < L and box[s + 1, 1] >= 0:
                    _grow(box, s, box[s + 1, 0], box[s + 1, 2])
                    _grow(box, s, box[s + 1, 1], box[s + 1, 3])
                if box[s, 1] >= 0:
                    share_cm = bases[s + 1] - band_cm if s + 1 < L else 32767
                    _derive(height, low, flags, clear2, e, s, box[s], climb, clear_cap, share_cm)
        else:
            for s in range(L):
                if box[s, 1] >= 0:
                    _derive(height, low, flags, clear2, e, s, box[s], climb, clear_cap)
        for k in range(n_new):
            s, i, j = new_goal[k, 0], new_goal[k, 1], new_goal[k, 2]
            goal_cells[e] += 1
            for di in range(-stop_cells, stop_cells + 1):
                for dj in range(-stop_cells, stop_cells + 1):
                    a, b = i + di, j + dj
                    inside = 0 <= a < size and 0 <= b < size
                    if inside and di * di + dj * dj <= stop_cells * stop_cells:
                        flags[e, s, a, b] |= NEAR_GOAL
        out_goal_pixels[e] = goal_px
        out_new_goal[e] = n_new


@nb.njit(cache=True, inline="always")
def _slot_of(foot, floor_spacing, L):
    """The slot of the floor an agent at elevation `foot` (m) stands on."""
    s = int(round(foot / floor_spacing)) + L // 2
    return min(max(s, 0), L - 1)


@nb.njit(cache=True)
def _derive(height, low, flags, clear2, e, s, b, climb, cap, share_cm=32767):
    """Recompute BLOCKED and the clearance around a dirty box of slot s.

    A cell whose surface is at least `share_cm` high (in the band of slot s + 1 too) is
    BLOCKED where slot s + 1 has it BLOCKED: the band cuts off what stands on such a cell
    (the side walls of a flight seen from it leave just their foot here, like a floor).
    """
    size = height.shape[2]
    climb_cm = int(round(climb * 100.0))
    i0, i1 = max(b[0] - 1, 0), min(b[1] + 1, size - 1)
    j0, j1 = max(b[2] - 1, 0), min(b[3] + 1, size - 1)
    for i in range(i0, i1 + 1):
        for j in range(j0, j1 + 1):
            f = flags[e, s, i, j] & ~np.uint8(BLOCKED)
            h = height[e, s, i, j]
            blocked = (f & BUMP) != 0
            if not blocked and h != UNKNOWN:
                if h - low[e, s, i, j] > climb_cm:
                    blocked = True
                elif h >= share_cm and (flags[e, s + 1, i, j] & BLOCKED):
                    blocked = True
                else:
                    for di in range(-1, 2):
                        for dj in range(-1, 2):
                            a, bb = i + di, j + dj
                            if 0 <= a < size and 0 <= bb < size:
                                hn = height[e, s, a, bb]
                                if hn != UNKNOWN and h - hn > climb_cm:
                                    blocked = True
            if blocked:
                f |= np.uint8(BLOCKED)
            flags[e, s, i, j] = f
    # Clearance of the cells within `cap` of the box, from the obstacles within 2 * cap.
    ci0, ci1 = max(i0 - cap, 0), min(i1 + cap, size - 1)
    cj0, cj1 = max(j0 - cap, 0), min(j1 + cap, size - 1)
    cap2 = cap * cap
    for i in range(ci0, ci1 + 1):
        for j in range(cj0, cj1 + 1):
            clear2[e, s, i, j] = cap2
    for i in range(max(ci0 - cap, 0), min(ci1 + cap, size - 1) + 1):
        for j in range(max(cj0 - cap, 0), min(cj1 + cap, size - 1) + 1):
            if (flags[e, s, i, j] & BLOCKED) == 0:
                continue
            for a in range(max(i - cap, ci0), min(i + cap, ci1) + 1):
                for bb in range(max(j - cap, cj0), min(j + cap, cj1) + 1):
                    d2 = (a - i) * (a - i) + (bb - j) * (bb - j)
                    if d2 < clear2[e, s, a, bb]:
                        clear2[e, s, a, bb] = d2


@nb.njit(cache=True)
def line_of_sight(height, sem, e, s, ti, tj, gi, gj, bit, eye):
    """Whether goal cell (gi, gj) shows over the height map from an eye above (ti, tj)."""
    n = 2 * max(abs(gi - ti), abs(gj - tj))
    hg = height[e, s, gi, gj]
    for k in range(1, n):
        t = k / n
        i = int(round(ti + t * (gi - ti)))
        j = int(round(tj + t * (gj - tj)))
        if (i == ti and j == tj) or (i == gi and j == gj):
            continue
        if sem[e, s, i, j] & bit:
            return True  # the goal object itself, nearer
        h = height[e, s, i, j]
        if h != UNKNOWN and h > eye + t * (hg - eye) + 5:
            return False
    return True


@nb.njit(cache=True)
def visible_goal(height, sem, e, s, i, j, bit, eye, offsets):
    """Flat (i * size + j) of the nearest goal cell seen from (s, i, j) over the map, or -1."""
    size = height.shape[2]
    for k in range(offsets.shape[0]):
        a, b = i + offsets[k, 0], j + offsets[k, 1]
        if 0 <= a < size and 0 <= b < size and (sem[e, s, a, b] & bit):
            if line_of_sight(height, sem, e, s, i, j, a, b, bit, eye):
                return a * size + b
    return -1


@nb.njit(cache=True, inline="always")
def blocked_beside(flags, e, s, a, b):
    """Whether cell (a, b) is an obstacle in a neighbouring slot.

    A slot keeps only the stairs below its floor plane (`_put_all`), so the side walls of a
    flight going down from it are known to the slot below only.
    """
    for s2 in (s - 1, s + 1):
        if 0 <= s2 < flags.shape[1] and (flags[e, s2, a, b] & BLOCKED):
            return True
    return False


@nb.njit(cache=True)
def mark_disc(flags, e, node, bit, radius, plane, size):
    """Set a flag on the cells within `radius` cells of a node."""
    s, i, j = node // plane, (node % plane) // size, node % size
    for a in range(max(i - radius, 0), min(i + radius + 1, size)):
        for b in range(max(j - radius, 0), min(j + radius + 1, size)):
            if (a - i) ** 2 + (b - j) ** 2 <= radius * radius:
                flags[e, s, a, b] |= bit
