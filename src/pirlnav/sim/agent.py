"""Batched agent motion and geodesic look-ups over a bank of navigation grids.

Habitat's discrete actions and body (REFERENCE.md): MOVE_FORWARD 0.25 m, TURN 30 degrees,
LOOK 30 degrees; no sliding: a blocked forward step stops at the last free point on its
straight line and never moves sideways. Poses are world foot positions (y on the walking
plane), yaw about +y (0 faces -z; left turns increase it) and camera pitch (> 0 looks up).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from pirlnav.config import SimConfig
from pirlnav.sim.navmesh import NavGrid

STOP, MOVE_FORWARD, TURN_LEFT, TURN_RIGHT, LOOK_UP, LOOK_DOWN = range(6)
ACTION_NAMES = ("STOP", "MOVE_FORWARD", "TURN_LEFT", "TURN_RIGHT", "LOOK_UP", "LOOK_DOWN")
MAX_PITCH = math.radians(90.0)  # camera pitch is kept within +-90 degrees


@dataclass(frozen=True, eq=False)
class NavBank:
    """K navigation grids packed into flat arrays (node index = off + (l * X + x) * Z + z)."""

    dims: np.ndarray
    """int64[K, 3]: (L, X, Z) of each grid."""
    offset: np.ndarray
    """int64[K]: start of each grid in the flat arrays."""
    height: np.ndarray
    """int32[sum L*X*Z]: voxel y of each node's walking plane, -1 for none."""
    navigable: np.ndarray
    """bool[sum L*X*Z]."""
    origin: np.ndarray
    """float64[K, 3]."""
    voxel_size: np.ndarray
    """float64[K]."""
    climb: np.ndarray
    """int64[K]: largest step between neighbouring nodes, voxels."""
    vertical: np.ndarray
    """bool[K]: paths are 3-D, their change of height included (NavGrid.vertical)."""


def build_nav_bank(grids: list[NavGrid]) -> NavBank:
    """Pack navigation grids, in the same order as the houses of the world bank."""
    sizes = [g.height.size for g in grids]
    return NavBank(
        dims=np.asarray([g.shape for g in grids], np.int64),
        offset=np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64),
        height=np.concatenate([g.height.ravel() for g in grids]).astype(np.int32),
        navigable=np.concatenate([g.navigable.ravel() for g in grids]),
        origin=np.asarray([g.origin for g in grids], np.float64),
        voxel_size=np.asarray([g.voxel_size for g in grids], np.float64),
        climb=np.asarray([g.climb for g in grids], np.int64),
        vertical=np.asarray([g.vertical for g in grids], np.bool_),
    )


@nb.njit(cache=True)
def node_near(k, px, pz, h_ref, climb, dims, offset, height, navigable, origin, vs):
    """Local node index (l*X + x)*Z + z of the navigable node in column (px, pz) whose
    walking plane is nearest h_ref (voxel units) and within climb of it, or -1."""
    L, X, Z = dims[k, 0], dims[k, 1], dims[k, 2]
    x = int(math.floor((px - origin[k, 0]) / vs[k]))
    z = int(math.floor((pz - origin[k, 2]) / vs[k]))
    if x < 0 or z < 0 or x >= X or z >= Z:
        return -1
    best, best_gap = -1, 1e9
    for layer in range(L):
        local = (layer * X + x) * Z + z
        i = offset[k] + local
        if navigable[i]:
            gap = abs(height[i] - h_ref)
            if gap <= climb[k] and gap < best_gap:
                best, best_gap = local, gap
    return best


@nb.njit(cache=True, inline="always")
def wrap_angle(angle):
    """Angle wrapped to [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


@nb.njit(cache=True)
def forward_move(k, x0, y0, z0, yaw, step, dims, offset, height, navigable, origin, vs, climb):
    """Where a forward step of `step` metres from (x0, y0, z0) at heading `yaw` ends in house
    k without sliding: (x, y, z, metres moved), stopping at the last free sub-step."""
    fx, fz = -math.sin(yaw), -math.cos(yaw)
    n_sub = int(math.ceil(step / (0.5 * vs[k])))
    h = (y0 - origin[k, 1]) / vs[k]
    done = 0.0
    for i in range(1, n_sub + 1):
        s = step * i / n_sub
        node = node_near(
            k, x0 + s * fx, z0 + s * fz, h, climb, dims, offset, height, navigable, origin, vs
        )
        if node < 0:
            break
        h = height[offset[k] + node]
        done = s
    return x0 + done * fx, origin[k, 1] + h * vs[k], z0 + done * fz, done


@nb.njit(cache=True)
def _step_kernel(
    actions,
    house,
    pos,
    yaw,
    pitch,
    dims,
    offset,
    height,
    navigable,
    origin,
    vs,
    climb,
    vertical,
    forward_step,
    turn,
    tilt,
    out_collided,
    out_moved,
):
    for e in range(actions.shape[0]):
        a = actions[e]
        out_collided[e] = False
        out_moved[e] = 0.0
        if a == TURN_LEFT:
            yaw[e] = wrap_angle(yaw[e] + turn)
        elif a == TURN_RIGHT:
            yaw[e] = wrap_angle(yaw[e] - turn)
        elif a == LOOK_UP:
            pitch[e] = min(pitch[e] + tilt, MAX_PITCH)
        elif a == LOOK_DOWN:
            pitch[e] = max(pitch[e] - tilt, -MAX_PITCH)
        elif a == MOVE_FORWARD:
            k = house[e]
            x, y, z, done = forward_move(
                k,
                pos[e, 0],
                pos[e, 1],
                pos[e, 2],
                yaw[e],
                forward_step,
                dims,
                offset,
                height,
                navigable,
                origin,
                vs,
                climb,
            )
            out_collided[e] = done < forward_step
            rise = y - pos[e, 1]
            pos[e, 0], pos[e, 1], pos[e, 2] = x, y, z
            out_moved[e] = math.sqrt(done * done + rise * rise) if vertical[k] else done


def step_agents(
    bank: NavBank,
    actions: np.ndarray,
    house: np.ndarray,
    pos: np.ndarray,
    yaw: np.ndarray,
    pitch: np.ndarray,
    forward_step: float = SimConfig.forward_step,
    turn_angle: float = math.radians(SimConfig.turn_angle),
    tilt_angle: float = math.radians(SimConfig.tilt_angle),
) -> tuple[np.ndarray, np.ndarray]:
    """Apply one action per agent in place; returns (collided bool[N], metres moved[N]: across
    the floor, or in 3-D where the house's paths count height).

    Angles in radians. Positions, yaws and pitches are updated in the arrays given.
    """
    n = len(actions)
    collided = np.empty(n, np.bool_)
    moved = np.empty(n, np.float64)
    _step_kernel(
        np.asarray(actions, np.int64),
        house,
        pos,
        yaw,
        pitch,
        bank.dims,
        bank.offset,
        bank.height,
        bank.navigable,
        bank.origin,
        bank.voxel_size,
        bank.climb,
        bank.vertical,
        float(forward_step),
        float(turn_angle),
        float(tilt_angle),
        collided,
        moved,
    )
    return collided, moved


@nb.njit(cache=True)
def point_distance(
    k, x, y, z, fields, field_offset, dims, offset, height, navigable, origin, vs, climb, vertical
):
    """Geodesic distance at a world point from a per-node field of house k: the smallest
    neighbouring column's value plus the straight hop to its centre (in 3-D where the house's
    paths count height, `vertical[k]`); inf off the grid."""
    node = node_near(
        k, x, z, (y - origin[k, 1]) / vs[k], climb, dims, offset, height, navigable, origin, vs
    )
    if node < 0:
        return np.inf
    L, X, Z = dims[k, 0], dims[k, 1], dims[k, 2]
    h = height[offset[k] + node]
    cx = (node // Z) % X
    cz = node % Z
    best = np.inf
    for ddx in range(-1, 2):
        for ddz in range(-1, 2):
            nx, nz = cx + ddx, cz + ddz
            if nx < 0 or nz < 0 or nx >= X or nz >= Z:
                continue
            for layer in range(L):
                local = (layer * X + nx) * Z + nz
                i = offset[k] + local
                if not navigable[i] or abs(height[i] - h) > climb[k]:
                    continue
                wx = origin[k, 0] + (nx + 0.5) * vs[k]
                wz = origin[k, 2] + (nz + 0.5) * vs[k]
                if vertical[k]:
                    dy = y - (origin[k, 1] + height[i] * vs[k])
                    hop = math.sqrt((x - wx) ** 2 + (z - wz) ** 2 + dy * dy)
                else:
                    hop = math.hypot(x - wx, z - wz)
                best = min(best, fields[field_offset + local] + hop)
    return best


@nb.njit(cache=True)
def _distance_kernel(
    house,
    pos,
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
    out,
):
    for e in range(house.shape[0]):
        out[e] = point_distance(
            house[e],
            pos[e, 0],
            pos[e, 1],
            pos[e, 2],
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


def geodesic_distance(
    bank: NavBank, house: np.ndarray, pos: np.ndarray, fields: np.ndarray, field_offset: np.ndarray
) -> np.ndarray:
    """Geodesic distance (m) of each agent to its goal, from a per-node distance field.

    `fields` is a flat float32 array of per-node fields; agent e's starts at field_offset[e]
    and is laid out like its house's grid. inf where the agent is off the navigable grid.
    """
    out = np.empty(len(house), np.float64)
    _distance_kernel(
        house,
        pos,
        np.asarray(field_offset, np.int64),
        fields,
        bank.dims,
        bank.offset,
        bank.height,
        bank.navigable,
        bank.origin,
        bank.voxel_size,
        bank.climb,
        bank.vertical,
        out,
    )
    return out


@nb.njit(cache=True)
def _pose_kernel(pos, yaw, start_pos, start_yaw, out_gps, out_compass):
    for e in range(pos.shape[0]):
        dx = pos[e, 0] - start_pos[e, 0]
        dz = pos[e, 2] - start_pos[e, 2]
        s, c = math.sin(start_yaw[e]), math.cos(start_yaw[e])
        out_gps[e, 0] = -s * dx - c * dz
        out_gps[e, 1] = c * dx - s * dz
        out_compass[e, 0] = wrap_angle(yaw[e] - start_yaw[e])


def pose_sensors(
    pos: np.ndarray, yaw: np.ndarray, start_pos: np.ndarray, start_yaw: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Habitat's episodic GPS (N, 2) and compass (N, 1), float32, in each start frame.

    GPS is [forward, right] of the start pose (Habitat's [-z, x]); the compass is the heading
    change since the start in [-pi, pi), larger after left turns.
    """
    n = len(pos)
    gps = np.empty((n, 2), np.float32)
    compass = np.empty((n, 1), np.float32)
    _pose_kernel(pos, yaw, start_pos, start_yaw, gps, compass)
    return gps, compass


def elevation_sensor(pos: np.ndarray, start_pos: np.ndarray) -> np.ndarray:
    """Height above the start (m), (N, 1) float32: the vertical axis of Habitat's 3-D GPS
    (`dimensionality: 3`), which the ObjectNav task leaves out; a policy reads it only when
    its config asks (`PolicyConfig.elevation`)."""
    return (pos[:, 1:2] - start_pos[:, 1:2]).astype(np.float32)
