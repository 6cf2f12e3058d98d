"""The shortest-path (SP) expert: greedy actions along the geodesic path to the nearest view point.

It reads the true map (REFERENCE.md, Demonstration sources): the env's navigation grid and its
per-node goal distance field. Each step it tries, for every heading it can reach by turning
(30-degree steps), the forward step it would then take (with the simulator's own collision
rule) and scores where it lands by the geodesic distance left plus a small cost per turn. It
moves forward when the current heading is best, else turns towards the best heading, and
calls STOP as soon as the agent stands where STOP succeeds.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from pirlnav.sim.agent import (
    MOVE_FORWARD,
    STOP,
    TURN_LEFT,
    TURN_RIGHT,
    forward_move,
    geodesic_distance,
    point_distance,
)
from pirlnav.task.env import ObjectNavEnv

TURN_COST = 0.05
"""Metres of remaining distance a turn is worth: breaks ties towards fewer turns."""


# cache=False: this kernel calls kernels of sim/agent.py, and numba's on-disk cache would not
# notice an edit there. Compiling takes about a second, once per process.
@nb.njit(cache=False)
def _sp_kernel(
    house,
    pos,
    yaw,
    dist,
    field_offset,
    fields,
    dims,
    offset,
    height,
    navigable,
    origin,
    vs,
    climb,
    vertical,
    success_distance,
    forward_step,
    turn,
    turn_cost,
    out,
):
    n_turns = int(round(2.0 * math.pi / turn))
    for e in range(house.shape[0]):
        if dist[e] < success_distance:
            out[e] = STOP
            continue
        k = house[e]
        best_k, best_score = 0, np.inf
        for j in range(n_turns):
            kk = j - (n_turns - 1) // 2  # turns to the left (> 0) or right (< 0)
            x, y, z, moved = forward_move(
                k,
                pos[e, 0],
                pos[e, 1],
                pos[e, 2],
                yaw[e] + kk * turn,
                forward_step,
                dims,
                offset,
                height,
                navigable,
                origin,
                vs,
                climb,
            )
            if moved <= 0.0:
                continue
            d = point_distance(
                k,
                x,
                y,
                z,
                fields,
                field_offset[e],
                dims,
                offset,
                height,
                navigable,
                origin,
                vs,
                climb,
                vertical,
            )
            score = d + turn_cost * abs(kk)
            if score < best_score:
                best_k, best_score = kk, score
        if best_k == 0 and best_score < np.inf:
            out[e] = MOVE_FORWARD
        elif best_k > 0:
            out[e] = TURN_LEFT
        else:
            out[e] = TURN_RIGHT


class ShortestPathExpert:
    """Batched SP expert over an ObjectNavEnv's true map (see the module docstring)."""

    def __init__(self, env: ObjectNavEnv, turn_cost: float = TURN_COST):
        self.env = env
        self.turn_cost = float(turn_cost)

    def act(self) -> np.ndarray:
        """Actions (N,) for the env's current poses."""
        env, bank, sim = self.env, self.env.nav_bank, self.env.config.sim
        dist = geodesic_distance(bank, env.house, env.position, env.fields, env.field_offset)
        out = np.empty(env.num_envs, np.int64)
        _sp_kernel(
            env.house,
            env.position,
            env.yaw,
            dist,
            env.field_offset,
            env.fields,
            bank.dims,
            bank.offset,
            bank.height,
            bank.navigable,
            bank.origin,
            bank.voxel_size,
            bank.climb,
            bank.vertical,
            env.config.task.success_distance,
            sim.forward_step,
            math.radians(sim.turn_angle),
            self.turn_cost,
            out,
        )
        return out
