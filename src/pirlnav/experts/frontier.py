"""The frontier-exploration (FE) expert: the paper's second automatic demonstration source.

PIRLNav §6 (after Chaplot et al. 2020): explore task-agnostically, building a top-down semantic
map, and once the goal category has been seen walk the shortest path on that map to it. Here:

- map (experts/mapping.py): layered height, obstacle and semantic maps from depth, GPS, compass,
  the elevation (proprioception) and the semantic sensor's categories; nothing else;
- explore: Dijkstra from the agent over known, body-inflated free cells (stairs included: a
  step of at most `climb` between cells) to the nearest frontier, a free cell beside an
  unknown one; a frontier the agent stood next to without seeing beyond is dropped;
- goal: once a goal cell is seen, Dijkstra (unknown cells allowed, at a cost) to the nearest
  free floor cell within `stop_radius` of a goal cell it can see over the map; there it turns
  to face the goal and calls STOP if the goal is in view, else rejects that spot;
- recover: a forward step that barely moves marks the cell ahead as a bump (an obstacle);
  an agent that has not moved for a while drops its target and turns at random;
- give up: with nothing reachable left it turns a full circle, then calls STOP;
- stairs (the `stairs` style of FE_STYLES only): it tilts the camera down to see a flight
  below it, maps the flight's walls in every slot and lets what it sees replace the floor
  it inferred.

The caller must `reset` the envs whose episode ended before the next `act` (the env's
observation after `done` is already the new episode's first).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from pirlnav.config import SimConfig
from pirlnav.experts.mapping import (
    BAD_TARGET,
    BLOCKED,
    BUMP,
    IGNORE,
    NEAR_GOAL,
    UNKNOWN,
    LayeredMaps,
    MapSpec,
    blocked_beside,
    integrate_kernel,
    mark_disc,
    visible_goal,
)
from pirlnav.sim.agent import LOOK_DOWN, LOOK_UP, MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT
from pirlnav.sim.categories import CATEGORY_ID

_MOVES = ((1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1))
KIND_NONE, KIND_FRONTIER, KIND_GOAL = 0, 1, 2

FE_STYLES = {
    "grid": {},
    "smooth": {"sight": 2.0, "keep_forward": 25.0},
    "stairs": {"look_down": True, "share_slots": True, "weak_guesses": True},
}
"""Named FrontierExpert settings: `grid` aims 0.4 m along its 8-connected grid path and
turns whenever the aim is half a turn off (the demos measured first); `smooth` aims at the
farthest path node in a straight line within 2 m and keeps walking while the aim is within
25 degrees (fewer zig-zags and inflections; measured in docs/agent-v1.md); `stairs` is `grid`
that also crosses flights of stairs between storeys: it looks down (LOOK_DOWN) where its path
goes down a flight or it would step into the unknown, and up again (LOOK_UP) on a floor, and
maps the tilted views; the walls of a flight seen from it, cut off or dropped by the slots'
bands, are obstacles in every slot; and what it sees replaces the floor it inferred (fills,
the body's disc). On the cross-storey M episodes of benchmark v2 (60 train houses) FE
success goes from 0.68 (grid) to 0.98. `grid` and `smooth` act exactly as they always did
(benchmark v1's demos)."""


@nb.njit(cache=True, inline="always")
def _wrap(a):
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@nb.njit(cache=True)
def _heap_push(keys, vals, n, k, v):
    i = n
    keys[i], vals[i] = k, v
    while i > 0:
        p = (i - 1) >> 1
        if keys[p] <= keys[i]:
            break
        keys[p], keys[i] = keys[i], keys[p]
        vals[p], vals[i] = vals[i], vals[p]
        i = p
    return n + 1


@nb.njit(cache=True)
def _heap_pop(keys, vals, n):
    k, v = keys[0], vals[0]
    n -= 1
    keys[0], vals[0] = keys[n], vals[n]
    i = 0
    while True:
        a, b, m = 2 * i + 1, 2 * i + 2, i
        if a < n and keys[a] < keys[m]:
            m = a
        if b < n and keys[b] < keys[m]:
            m = b
        if m == i:
            break
        keys[m], keys[i] = keys[i], keys[m]
        vals[m], vals[i] = vals[i], vals[m]
        i = m
    return k, v, n


@nb.njit(cache=True)
def _search(
    e,
    start,
    want_goal,
    optimistic,
    relaxed,
    th,
    turn,
    turn_cost,
    height,
    flags,
    clear2,
    sem,
    goal,
    offsets,
    dist,
    parent,
    closed,
    ref,
    stamp,
    keys,
    vals,
    climb_cm,
    cam_cm,
    spacing_cm,
    inflate2,
    cap2,
    probe2,
    max_pops,
    out_goal,
    share_cm=0,
):
    """Dijkstra from `start` to the nearest goal target (want_goal) or frontier; node or -1.

    Costs are in cells, higher near obstacles; leaving the start costs the turns to face the
    first step. `optimistic` lets paths cross unknown cells; `relaxed` accepts frontiers in the
    inflated margin of obstacles (always accepted within sqrt(probe2) cells of the start: the
    agent probes those, and a flight of stairs is narrow). With `share_cm` > 0 (the slots'
    band, cm), cells that lie in the next slot's band too (mapping: `share`) are like those
    below a slot's floor plane: an unknown neighbour that is an obstacle in a neighbouring
    slot is no frontier (the side walls of a flight, cut off by the band).
    """
    L, size = height.shape[1], height.shape[2]
    plane = size * size
    bit = np.uint8(1 << goal)
    n = _heap_push(keys, vals, 0, 0.0, start)
    dist[start] = 0.0
    parent[start] = -1
    closed[start] = -stamp  # "open in this search"
    s0 = start // plane
    i_s, j_s = (start % plane) // size, start % size
    h0 = height[e, s0, i_s, j_s]
    ref[start] = h0 if h0 != UNKNOWN else 0
    pops = 0
    while n > 0 and pops < max_pops:
        d, node, n = _heap_pop(keys, vals, n)
        if closed[node] == stamp or d > dist[node]:
            continue
        closed[node] = stamp
        pops += 1
        s = node // plane
        i = (node % plane) // size
        j = node % size
        h = height[e, s, i, j]
        f = flags[e, s, i, j]
        if h != UNKNOWN:
            base = (s - L // 2) * spacing_cm
            if want_goal:
                if (f & NEAR_GOAL) and not (f & BAD_TARGET) and abs(h - base) <= 5:
                    g = visible_goal(height, sem, e, s, i, j, bit, h + cam_cm, offsets)
                    if g >= 0:
                        out_goal[0] = s * plane + g
                        return node
                    flags[e, s, i, j] &= ~np.uint8(NEAR_GOAL)
            elif not (f & IGNORE) and (
                relaxed
                or clear2[e, s, i, j] > inflate2
                or (i - i_s) ** 2 + (j - j_s) ** 2 <= probe2
            ):
                frontier = False
                below = h < base - 10  # stairs under this slot's floor plane
                # ... or in the next slot's band too (its walls are cut off here)
                shared = share_cm > 0 and s + 1 < L and h >= base + spacing_cm - share_cm
                for k in range(4):
                    a, b = i + _MOVES[k][0], j + _MOVES[k][1]
                    if 0 <= a < size and 0 <= b < size and height[e, s, a, b] == UNKNOWN:
                        elsewhere = (below or shared) and blocked_beside(flags, e, s, a, b)
                        for s2 in (s - 1, s + 1):
                            if 0 <= s2 < L:
                                h2 = height[e, s2, a, b]
                                if h2 != UNKNOWN and abs(h2 - h) <= climb_cm:
                                    elsewhere = True  # the same surface, in a neighbouring slot
                        if not elsewhere:
                            frontier = True
                if frontier:
                    return node
        r = ref[node]
        for k in range(8):
            di, dj = _MOVES[k]
            a, b = i + di, j + dj
            if a < 0 or b < 0 or a >= size or b >= size:
                continue
            fb = flags[e, s, a, b]
            if fb & BLOCKED:
                continue
            hb = height[e, s, a, b]
            if hb == UNKNOWN:
                if not optimistic:
                    continue
                if r < (s - L // 2) * spacing_cm - 10 and blocked_beside(flags, e, s, a, b):
                    continue
            elif abs(hb - r) > climb_cm:
                continue
            if k >= 4:  # no corner cutting past obstacles
                if (flags[e, s, a, j] & BLOCKED) or (flags[e, s, i, b] & BLOCKED):
                    continue
                if not optimistic and (
                    height[e, s, a, j] == UNKNOWN or height[e, s, i, b] == UNKNOWN
                ):
                    continue
            c2 = clear2[e, s, a, b]
            cost = 1.0 + 2.0 * max(0.0, 1.0 - math.sqrt(c2) / math.sqrt(cap2))
            if c2 <= inflate2:
                cost += 8.0
            if hb == UNKNOWN:
                cost += 2.0
            nd = d + cost * (1.4142135 if k >= 4 else 1.0)
            if node == start:
                turns = round(abs(_wrap(math.atan2(-dj, di) - th)) / turn)
                nd += turn_cost * turns
            m = node + di * size + dj
            if closed[m] == stamp:
                continue
            if closed[m] != -stamp or nd < dist[m]:
                closed[m] = -stamp
                dist[m] = nd
                parent[m] = node
                ref[m] = hb if hb != UNKNOWN else r
                if n >= keys.shape[0]:
                    return -1
                n = _heap_push(keys, vals, n, nd, m)
        # Portals: the same surface known in a neighbouring slot (a flight of stairs).
        if h != UNKNOWN and not (f & BLOCKED):
            for s2 in (s - 1, s + 1):
                if s2 < 0 or s2 >= L:
                    continue
                h2 = height[e, s2, i, j]
                if h2 == UNKNOWN or abs(h2 - h) > 5 or (flags[e, s2, i, j] & BLOCKED):
                    continue
                m = node + (s2 - s) * plane
                nd = d + 0.5
                if closed[m] == stamp:
                    continue
                if closed[m] != -stamp or nd < dist[m]:
                    closed[m] = -stamp
                    dist[m] = nd
                    parent[m] = node
                    ref[m] = h2
                    if n >= keys.shape[0]:
                        return -1
                    n = _heap_push(keys, vals, n, nd, m)
    return -1


@nb.njit(cache=True)
def _unsafe(flags, e, s, ax, ay, th, step, cell, half, size):
    """Whether a forward step of `step` m crosses a BLOCKED cell of slot s: 0 no, 1 yes,
    2 yes and beside a bump (a certain obstacle)."""
    out = 0
    for k in range(1, 5):
        t = step * k / 4.0
        i = int(math.floor((ax + t * math.cos(th)) / cell)) + half
        j = int(math.floor((ay - t * math.sin(th)) / cell)) + half
        if 0 <= i < size and 0 <= j < size and (flags[e, s, i, j] & BLOCKED):
            out = 1
            for a in range(max(i - 1, 0), min(i + 2, size)):
                for b in range(max(j - 1, 0), min(j + 2, size)):
                    if flags[e, s, a, b] & BUMP:
                        return 2
    return out


@nb.njit(cache=True)
def _clear_line(height, flags, clear2, e, s, ax, ay, bx, by, cell, half, size, inflate2):
    """Whether the straight segment from (ax, ay) to (bx, by) stays on known cells of slot s
    outside the obstacles' inflated margin (sampled every half cell)."""
    n = int(math.ceil(math.hypot(bx - ax, by - ay) / (0.5 * cell))) + 1
    for k in range(1, n + 1):
        t = k / n
        i = int(math.floor((ax + t * (bx - ax)) / cell)) + half
        j = int(math.floor((ay + t * (by - ay)) / cell)) + half
        if i < 0 or j < 0 or i >= size or j >= size:
            return False
        if height[e, s, i, j] == UNKNOWN or (flags[e, s, i, j] & BLOCKED):
            return False
        if clear2[e, s, i, j] <= inflate2:
            return False
    return True


@nb.njit(cache=True)
def _path_drop(height, e, path, n_path, plane, size, half, cell, ax, ay, foot_cm, reach):
    """Lowest known height (cm, relative to the feet, at most 0) of the path nodes within
    `reach` m of the agent (path[n_path - 1] is the agent's node, path[0] the target)."""
    low = 0
    for k in range(n_path - 1, -1, -1):
        node = path[k]
        p = node % plane
        px = (p // size - half + 0.5) * cell
        py = (p % size - half + 0.5) * cell
        if (px - ax) ** 2 + (py - ay) ** 2 > reach * reach:
            break
        h = height[e, node // plane, p // size, p % size]
        if h != UNKNOWN and h - foot_cm < low:
            low = h - foot_cm
    return low


@nb.njit(cache=True)
def plan_kernel(
    gps,
    compass,
    foot,
    goal,
    goal_pixels,
    new_goal,
    stuck,
    rand_turn,
    steps,
    last_action,
    goal_retry,
    spin,
    nudge,
    last_target,
    last_kind,
    height,
    flags,
    clear2,
    sem,
    goal_cells,
    offsets,
    dist,
    parent,
    closed,
    ref,
    stamp_box,
    keys,
    vals,
    path,
    cell,
    climb,
    cam_h,
    spacing,
    inflate2,
    cap2,
    min_frontier,
    lookahead,
    step_len,
    turn,
    max_pops,
    sight,
    keep_forward,
    out,
    out_drop=None,
    out_probe=None,
    drop_reach=2.0,
    share_cm=0,
):
    """One action per environment (see the module docstring); updates the planner state.

    Stairs (off by default): `out_drop` gets the lowest known height (cm, relative to the
    feet; 0 without a target) of its target and of the path nodes within `drop_reach` m;
    `out_probe` 1 where the action probes a frontier in the blind zone, else 0; `share_cm`
    see `_search`.
    """
    L, size = height.shape[1], height.shape[2]
    plane = size * size
    half = size // 2
    climb_cm = int(round(climb * 100.0))
    cam_cm = int(round(cam_h * 100.0))
    spacing_cm = int(round(spacing * 100.0))
    tol = 0.5 * turn + 1e-3
    out_goal = np.zeros(1, np.int64)
    for e in range(gps.shape[0]):
        ax, ay, th = float(gps[e, 0]), float(gps[e, 1]), float(compass[e])
        s0 = min(max(int(round(foot[e] / spacing)) + L // 2, 0), L - 1)
        i0 = min(max(int(math.floor(ax / cell)) + half, 0), size - 1)
        j0 = min(max(int(math.floor(ay / cell)) + half, 0), size - 1)
        start = s0 * plane + i0 * size + j0
        out[e] = -1
        foot_cm = int(round(foot[e] * 100.0))
        if out_drop is not None:
            out_drop[e] = 0
        if out_probe is not None:
            out_probe[e] = 0
        if stuck[e]:
            if last_kind[e] == KIND_FRONTIER:
                mark_disc(flags, e, last_target[e], IGNORE, 1, plane, size)
            elif last_kind[e] == KIND_GOAL:
                mark_disc(flags, e, last_target[e], BAD_TARGET, 2, plane, size)
            last_kind[e] = KIND_NONE
            out[e] = rand_turn[e]
            continue
        if new_goal[e] > 0:
            goal_retry[e] = 0
        goal_mode = goal_cells[e] > 0 and steps[e] >= goal_retry[e]
        relaxed = False
        for _ in range(8):
            stamp_box[0] += 1
            tgt = _search(
                e,
                start,
                goal_mode,
                goal_mode,
                relaxed,
                th,
                turn,
                step_len / cell,
                height,
                flags,
                clear2,
                sem,
                goal[e],
                offsets,
                dist,
                parent,
                closed,
                ref,
                stamp_box[0],
                keys,
                vals,
                climb_cm,
                cam_cm,
                spacing_cm,
                inflate2,
                cap2,
                int((min_frontier / cell) ** 2),
                max_pops,
                out_goal,
                share_cm,
            )
            if tgt < 0:
                if goal_mode:
                    goal_retry[e] = steps[e] + 10
                    goal_mode = False
                    continue
                if not relaxed:
                    relaxed = True
                    continue
                break
            last_target[e] = tgt
            last_kind[e] = KIND_GOAL if goal_mode else KIND_FRONTIER
            if goal_mode and tgt == start:
                g = out_goal[0] % plane
                gx = (g // size - half + 0.5) * cell
                gy = (g % size - half + 0.5) * cell
                delta = _wrap(math.atan2(-(gy - ay), gx - ax) - th)
                if abs(delta) > tol:
                    out[e] = TURN_LEFT if delta > 0 else TURN_RIGHT
                elif goal_pixels[e] > 0:
                    out[e] = STOP
                else:  # the goal is not in view from here after all
                    mark_disc(flags, e, start, BAD_TARGET, 2, plane, size)
                    continue
                break
            p = tgt % plane
            tx = (p // size - half + 0.5) * cell
            ty = (p % size - half + 0.5) * cell
            if out_drop is not None:
                ht = height[e, tgt // plane, p // size, p % size]
                out_drop[e] = min(ht - foot_cm, 0) if ht != UNKNOWN else 0
            if not goal_mode and (tx - ax) ** 2 + (ty - ay) ** 2 < min_frontier * min_frontier:
                # A frontier beside the agent lies in the camera's blind zone (the floor shows
                # from ~1 m): step into the unknown side once (a stair tread gets climbed, a
                # wall bumped), then drop this frontier.
                ti, tj = p // size, p % size
                ux, uy = 0.0, 0.0
                for k in range(4):
                    a, b = ti + _MOVES[k][0], tj + _MOVES[k][1]
                    if 0 <= a < size and 0 <= b < size and height[e, tgt // plane, a, b] == UNKNOWN:
                        ux += _MOVES[k][0]
                        uy += _MOVES[k][1]
                norm = math.hypot(ux, uy)
                if norm == 0.0:
                    norm, ux = 1.0, 1.0
                wx, wy = tx + 0.5 * ux / norm, ty + 0.5 * uy / norm
                delta = _wrap(math.atan2(-(wy - ay), wx - ax) - th)
                if abs(delta) > tol:
                    out[e] = TURN_LEFT if delta > 0 else TURN_RIGHT
                    break
                mark_disc(flags, e, tgt, IGNORE, 1, plane, size)
                if _unsafe(flags, e, s0, ax, ay, th, step_len, cell, half, size) > 0:
                    continue
                out[e] = MOVE_FORWARD
                if out_probe is not None:
                    out_probe[e] = 1
                break
            # Walk the path back to the agent; aim at its first node `lookahead` away.
            n_path = 0
            node = tgt
            while node >= 0 and n_path < path.shape[0]:
                path[n_path] = node
                n_path += 1
                node = parent[node]
            if out_drop is not None:
                out_drop[e] = min(
                    out_drop[e],
                    _path_drop(
                        height,
                        e,
                        path,
                        n_path,
                        plane,
                        size,
                        half,
                        cell,
                        ax,
                        ay,
                        foot_cm,
                        drop_reach,
                    ),
                )
            wx, wy = 0.0, 0.0
            aim = 0
            for k in range(n_path - 1, -1, -1):
                aim = k
                p = path[k] % plane
                wx = (p // size - half + 0.5) * cell
                wy = (p % size - half + 0.5) * cell
                if (wx - ax) ** 2 + (wy - ay) ** 2 >= lookahead * lookahead:
                    break
            # String-pulling: aim at the farthest node within `sight` m that a straight line
            # from the agent reaches on known free floor (fewer, steadier turns).
            if sight > lookahead:
                for k in range(aim - 1, -1, -1):
                    if path[k] // plane != s0:
                        break
                    p = path[k] % plane
                    px = (p // size - half + 0.5) * cell
                    py = (p % size - half + 0.5) * cell
                    if (px - ax) ** 2 + (py - ay) ** 2 > sight * sight:
                        break
                    if not _clear_line(
                        height, flags, clear2, e, s0, ax, ay, px, py, cell, half, size, inflate2
                    ):
                        break
                    wx, wy = px, py
            delta = _wrap(math.atan2(-(wy - ay), wx - ax) - th)
            wide = tol + (turn if nudge[e] != 0 else 0.0)
            if last_action[e] == MOVE_FORWARD:
                wide = max(wide, keep_forward)
            if abs(delta) <= wide:
                # Heights may block a step the body can take (a squeeze): after two turns
                # that did not help, try it; never into a bump.
                risk = _unsafe(flags, e, s0, ax, ay, th, step_len, cell, half, size)
                if risk == 2 and nudge[e] >= 2:  # the way there runs into a bump: drop it
                    nudge[e] = 0
                    if goal_mode:
                        mark_disc(flags, e, tgt, BAD_TARGET, 2, plane, size)
                    else:
                        mark_disc(flags, e, tgt, IGNORE, 1, plane, size)
                    continue
                if risk == 2 or (risk == 1 and nudge[e] < 2):
                    nudge[e] += 1
                    out[e] = TURN_LEFT if delta >= 0 else TURN_RIGHT
                else:
                    nudge[e] = 0
                    out[e] = MOVE_FORWARD
            else:
                want = TURN_LEFT if delta > 0 else TURN_RIGHT
                undo = TURN_RIGHT if want == TURN_LEFT else TURN_LEFT
                # Never undo the last turn when either heading is within a turn of the aim:
                # the path (and so the aim) may depend on the heading and flip back and forth.
                if (
                    last_action[e] == undo
                    and abs(delta) <= turn + tol
                    and _unsafe(flags, e, s0, ax, ay, th, step_len, cell, half, size) == 0
                ):
                    out[e] = MOVE_FORWARD
                else:
                    out[e] = want
            break
        if out[e] >= 0:
            spin[e] = 0
        else:
            last_kind[e] = KIND_NONE
            spin[e] += 1
            out[e] = TURN_LEFT if spin[e] <= round(2.0 * math.pi / turn) else STOP


def _disc_offsets(radius: int) -> np.ndarray:
    """Cell offsets within `radius`, nearest first (ties in a fixed order)."""
    r = np.arange(-radius, radius + 1)
    di, dj = np.meshgrid(r, r, indexing="ij")
    d2 = di**2 + dj**2
    keep = d2 <= radius * radius
    order = np.lexsort((dj[keep], di[keep], d2[keep]))
    return np.stack([di[keep][order], dj[keep][order]], axis=1).astype(np.int64)


class FrontierExpert:
    """Batched frontier-exploration expert for ObjectNav (see the module docstring).

    It sees only what `act` is given: depth, GPS, compass, objectgoal, the semantic sensor's
    categories and the elevation change since the episode start, plus its own memory; an
    episode's actions depend only on `seed` and that episode's observations.

    `sim` gives the camera and body; `cell` and `map_size` (m) the map grid around the start;
    `floor_spacing` the expected height between floors; `stop_radius` how near a seen goal
    cell it stops; `lookahead` how far along its path it aims, or with `sight` > lookahead
    the farthest path node within `sight` m in a straight line over known free floor;
    `keep_forward` (degrees) how far off the aim may be before a walking agent turns (0:
    half a turn, as when standing); a frontier nearer than
    `probe_radius` is probed; `stuck_steps` steps within 0.3 m count as stuck; `max_pops`
    bounds one path search. Stairs (all off by default): `look_down` tilts the camera down
    (LOOK_DOWN) where its path goes down a flight of stairs or it would step into the
    unknown, and up again (LOOK_UP) on a floor, and maps the tilted views (a level camera
    sees no tread of a flight below it: see `_look`); `share_slots` makes the slots share
    what they know of a flight's walls (mapping: `share`); `weak_guesses` lets what it sees
    replace the floor it inferred (mapping: `weak`).
    """

    def __init__(
        self,
        num_envs: int,
        sim: SimConfig,
        seed: int = 0,
        cell: float = 0.1,
        map_size: float = 33.0,
        floor_spacing: float = 2.6,
        stop_radius: float = 0.8,
        lookahead: float = 0.4,
        sight: float = 0.0,
        keep_forward: float = 0.0,
        probe_radius: float = 0.35,
        stuck_steps: int = 24,
        max_pops: int = 60_000,
        look_down: bool = False,
        share_slots: bool = False,
        weak_guesses: bool = False,
    ):
        if num_envs < 1:
            raise ValueError(f"num_envs must be at least 1, got {num_envs}")
        self.num_envs = int(num_envs)
        self.sim = sim
        self.seed = int(seed)
        size = int(math.ceil(map_size / cell / 2.0)) * 2
        self.spec = MapSpec(
            cell=cell,
            size=size,
            floor_spacing=floor_spacing,
            climb=sim.max_climb + 0.05,
            camera_height=sim.camera_height,
            inflate=sim.agent_radius + 0.5 * cell,
            stop_radius=stop_radius,
        )
        self.maps = LayeredMaps(self.num_envs, self.spec)
        self.focal = 0.5 * sim.width / math.tan(math.radians(sim.hfov) / 2.0)
        self.lookahead = float(lookahead)
        self.sight = float(sight)
        self.keep_forward = float(keep_forward)
        self.probe_radius = float(probe_radius)
        self.stuck_steps = int(stuck_steps)
        self.max_pops = int(max_pops)
        self.look_down = bool(look_down)
        self.share_slots = bool(share_slots)
        self.weak_guesses = bool(weak_guesses)
        self._offsets = _disc_offsets(self.spec.stop_cells + 1)
        n = self.num_envs
        nodes = self.spec.layers * size * size
        self._dist = np.zeros(nodes, np.float64)
        self._parent = np.zeros(nodes, np.int64)
        self._closed = np.zeros(nodes, np.int64)
        self._ref = np.zeros(nodes, np.int64)
        self._stamp = np.zeros(1, np.int64)
        self._keys = np.zeros(8 * self.max_pops + 64, np.float64)
        self._vals = np.zeros(8 * self.max_pops + 64, np.int64)
        self._path = np.zeros(nodes, np.int64)
        self._steps = np.zeros(n, np.int64)
        self._last_action = np.full(n, -1, np.int64)
        self._last_gps = np.zeros((n, 2))
        self._history = np.zeros((n, self.stuck_steps, 2))
        self._goal_retry = np.zeros(n, np.int64)
        self._spin = np.zeros(n, np.int64)
        self._nudge = np.zeros(n, np.int64)
        self._last_target = np.full(n, -1, np.int64)
        self._last_kind = np.zeros(n, np.int64)
        self._pitch = np.zeros(n)
        self._drop = np.zeros(n, np.int64)
        self._probe = np.zeros(n, np.int64)
        self._flight = np.zeros(n, np.int64)
        self._floor = np.zeros(n)
        self._rngs = [np.random.default_rng(self.seed) for _ in range(n)]

    def reset(self, envs: np.ndarray) -> None:
        """Forget the maps and state of these envs: their next observation starts an episode."""
        envs = np.asarray(envs, np.int64).reshape(-1)
        if len(envs) == 0:
            return
        self.maps.reset(envs)
        for e in envs:  # an episode's actions depend on the seed and its observations only
            self._rngs[e] = np.random.default_rng(self.seed)
        for arr, value in (
            (self._steps, 0),
            (self._last_action, -1),
            (self._goal_retry, 0),
            (self._spin, 0),
            (self._nudge, 0),
            (self._last_target, -1),
            (self._last_kind, KIND_NONE),
        ):
            arr[envs] = value
        self._pitch[envs] = 0.0
        self._floor[envs] = 0.0
        self._flight[envs] = 0

    def act(self, obs: dict, categories: np.ndarray, elevation: np.ndarray) -> np.ndarray:
        """Actions (N,) int64 for a batch of observations (see the module docstring).

        `categories` is the semantic sensor's category image (N, H, W) and `elevation` (N,)
        the agent's height change since its episode start in metres.
        """
        sim, spec = self.sim, self.spec
        n = self.num_envs
        gps = np.asarray(obs["gps"], np.float64).reshape(n, 2)
        compass = np.asarray(obs["compass"], np.float64).reshape(n)
        goal = np.asarray(obs["objectgoal"], np.int64).reshape(n)
        depth = np.ascontiguousarray(np.asarray(obs["depth"], np.float32)[..., 0])
        cats = np.ascontiguousarray(categories, np.int32)
        foot = np.asarray(elevation, np.float64).reshape(n)
        if depth.shape[1:] != (sim.height, sim.width) or cats.shape != depth.shape:
            raise ValueError(
                f"expected {sim.height}x{sim.width} images for {n} envs, got "
                f"depth {depth.shape} and categories {cats.shape}"
            )
        # A forward step that fell short hit something just ahead of the body: mark three
        # cells across its front (where exactly is unknown).
        moved = np.hypot(*(gps - self._last_gps).T)
        bumped = (self._last_action == MOVE_FORWARD) & (moved < sim.forward_step - 0.02)
        ahead = sim.agent_radius + 0.5 * spec.cell
        fwd = np.stack([np.cos(compass), -np.sin(compass)], axis=1)
        side = np.stack([np.sin(compass), np.cos(compass)], axis=1)
        bump_xy = np.stack([gps + ahead * fwd + k * 0.08 * side for k in (-1, 0, 1)], axis=1)
        goal_pixels = np.zeros(n, np.int64)
        new_goal = np.zeros(n, np.int64)
        m = self.maps
        pitch = None
        if self.look_down:
            self._track_stairs(foot)
            pitch = self._pitch
        integrate_kernel(
            depth,
            cats,
            gps,
            compass,
            foot,
            goal,
            bump_xy,
            bumped,
            CATEGORY_ID["stairs"],
            m.height,
            m.low,
            m.flags,
            m.clear2,
            m.sem,
            m.goal_cells,
            self.focal,
            sim.depth_min,
            sim.depth_max,
            sim.normalize_depth,
            spec.camera_height,
            spec.cell,
            spec.floor_spacing,
            spec.band,
            spec.climb,
            spec.clear_cap,
            spec.stop_cells,
            spec.fill_gap,
            sim.agent_radius,
            goal_pixels,
            new_goal,
            pitch,
            self.share_slots,
            self.weak_guesses,
        )
        # Stuck: never farther than 0.3 m from here over the last `stuck_steps` steps.
        k = self.stuck_steps
        self._history[np.arange(n), self._steps % k] = gps
        spread = np.hypot(*(self._history - gps[:, None]).transpose(2, 0, 1)).max(axis=1)
        stuck = (self._steps >= k) & (spread < 0.3)
        rand_turn = np.zeros(n, np.int64)
        for e in np.flatnonzero(stuck):
            rand_turn[e] = TURN_LEFT if self._rngs[e].random() < 0.5 else TURN_RIGHT
            self._history[e] = gps[e] + 1e3  # restart the window
        actions = np.zeros(n, np.int64)
        plan_kernel(
            gps,
            compass,
            foot,
            goal,
            goal_pixels,
            new_goal,
            stuck,
            rand_turn,
            self._steps,
            self._last_action,
            self._goal_retry,
            self._spin,
            self._nudge,
            self._last_target,
            self._last_kind,
            m.height,
            m.flags,
            m.clear2,
            m.sem,
            m.goal_cells,
            self._offsets,
            self._dist,
            self._parent,
            self._closed,
            self._ref,
            self._stamp,
            self._keys,
            self._vals,
            self._path,
            spec.cell,
            spec.climb,
            spec.camera_height,
            spec.floor_spacing,
            spec.inflate2,
            spec.clear_cap**2,
            self.probe_radius,
            self.lookahead,
            sim.forward_step,
            math.radians(sim.turn_angle),
            self.max_pops,
            self.sight,
            math.radians(self.keep_forward),
            actions,
            self._drop if self.look_down else None,
            self._probe if self.look_down else None,
            2.0,
            int(round(spec.band * 100.0)) if self.share_slots else 0,
        )
        if self.look_down:
            actions = self._look(actions, foot)
        self._steps += 1
        self._last_action = actions.copy()
        self._last_gps = gps.copy()
        return actions

    def _track_stairs(self, foot: np.ndarray) -> None:
        """Update the camera's tilt (from the LOOK actions taken since the reset) and which
        way each agent goes on a flight of stairs: -1 (+1) while it stands below (above) the
        floor it last stood on, 0 on a floor (within 5 cm of a floor plane of the
        `floor_spacing` prior). A step back up on the way down is no change of mind."""
        tilt = math.radians(self.sim.tilt_angle)
        self._pitch += np.where(self._last_action == LOOK_UP, tilt, 0.0)
        self._pitch -= np.where(self._last_action == LOOK_DOWN, tilt, 0.0)
        self._pitch = np.clip(self._pitch, -0.5 * math.pi, 0.5 * math.pi)
        on = self._on_floor(foot)
        self._floor[on] = foot[on]
        self._flight = np.where(on, 0, np.where(foot < self._floor, -1, 1))

    def _on_floor(self, foot: np.ndarray) -> np.ndarray:
        """Whether each agent stands within 5 cm of a floor plane (the `floor_spacing` prior)."""
        spacing = self.spec.floor_spacing
        return np.abs(foot - spacing * np.round(foot / spacing)) <= 0.05

    def _look(self, actions: np.ndarray, foot: np.ndarray) -> np.ndarray:
        """The planned actions, with a LOOK_DOWN where a level camera would go down a flight
        of stairs or step into its blind zone, and a LOOK_UP where a tilted one stands on a
        floor with nothing below it to see.

        Why: a flight falls at ~34 degrees and the level camera's lowest ray at 39.5 (79
        degree FOV) meets it only ~5.6 m ahead, past its end: from its top and on it the
        treads below stay unknown, and the grid expert walked down blind, one probed cell at
        a time, on guessed heights that blocked its own way. Tilted 30 degrees down it sees
        the flight from ~0.4 m ahead to the floor below, and the floor at its feet.
        """
        tilt = math.radians(self.sim.tilt_angle)
        level = self._pitch > -0.5 * tilt
        busy = (actions == STOP) & (self._spin == 0)  # the goal is in view: leave it
        # Down: the path runs more than a tread below the feet, the agent is going down a
        # flight, or it would step into the unknown (at a stair top: the treads below).
        down = (self._drop < -10) | (self._flight < 0) | (self._probe > 0)
        up = ~down & self._on_floor(foot) & ~level
        out = actions.copy()
        out[down & level & ~busy] = LOOK_DOWN
        out[up & ~busy] = LOOK_UP
        return out

    def executed(self, actions: np.ndarray) -> None:
        """Tell the expert which actions the envs took after its last `act`, when someone
        else drove (DAgger: the learner's). Its bump detector, its rules about undoing a
        turn and walking on, and (with `look_down`) its camera's tilt read the action taken,
        not the one it proposed."""
        self._last_action = np.asarray(actions, np.int64).reshape(self.num_envs).copy()
