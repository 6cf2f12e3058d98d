"""Batched RGB-D-semantic rendering of a WorldBank by voxel ray casting.

One call renders every environment of a batch. Each pixel's ray skips empty space through
the chessboard distance field (it leaves the largest empty cube around its voxel in one step)
and meets floor and ceiling slabs analytically at their planes. `_cast_pixel` is plain scalar
code over flat arrays, so the same source can be compiled for a CUDA device later.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from pirlnav.sim.world import WorldBank

HFOV_DEG = 79.0  # REFERENCE.md: RGB and depth HFOV
DEPTH_MIN, DEPTH_MAX = 0.5, 5.0  # REFERENCE.md: Habitat's normalised depth range
MAX_ITERATIONS = 1024
_EPS = 1e-7

# Lambert-like constants per face (x+, x-, y+, y-, z+, z-): light from above, slightly +x +z.
_FACE_SHADE = np.array([0.86, 0.72, 1.0, 0.58, 0.79, 0.66], np.float32)


@nb.njit(cache=True, fastmath=True, inline="always")
def _hash3(x, y, z):
    h = (x * 73856093) ^ (y * 19349663) ^ (z * 83492791)
    h = (h ^ (h >> 13)) * 1274126177
    return ((h ^ (h >> 16)) & 1023) / 1023.0


@nb.njit(cache=True, fastmath=True, inline="always")
def _wave(x):
    """A sine-like wave of period 1 in [-1, 1], without a libm call (hot path)."""
    tri = 1.0 - 4.0 * abs(x - math.floor(x) - 0.5)
    return tri * (1.5 - 0.5 * tri * tri)


@nb.njit(cache=True, fastmath=True, inline="always")
def _texture(kind, freq, u, v, ix, iy, iz):
    """Brightness factor of a procedural texture at in-face coordinates (u, v) in metres."""
    if kind == 1:  # wood: wavy grain along u
        return 0.86 + 0.14 * _wave(v * freq + 0.32 * _wave(0.2 * u * freq))
    if kind == 2:  # tiles with dark grout
        fu = u * freq - math.floor(u * freq)
        fv = v * freq - math.floor(v * freq)
        return 0.62 if (fu < 0.08 or fv < 0.08) else 1.0
    if kind == 3:  # fabric: fine checker
        return 0.88 if (int(math.floor(u * freq)) + int(math.floor(v * freq))) & 1 else 1.0
    if kind == 4:  # stripes
        return 0.76 if int(math.floor(u * freq)) & 1 else 1.0
    if kind == 5:  # per-voxel noise
        return 0.8 + 0.2 * _hash3(ix, iy, iz)
    return 1.0


@nb.njit(cache=True, fastmath=True, inline="always")
def _shade(
    out_rgb, e, r, c, pm, face, wx, wy, wz, ix, iy, iz, t,
    palette, texture, texture_frequency, face_shade,
):  # fmt: skip
    """Write the colour of a hit: material pm's colour x texture x face light x distance."""
    if face < 2:
        tu, tv = wz, wy
    elif face < 4:
        tu, tv = wx, wz
    else:
        tu, tv = wx, wy
    tex = _texture(texture[pm], texture_frequency[pm], tu, tv, ix, iy, iz)
    light = face_shade[face] * tex / (1.0 + 0.035 * t)
    for ch in range(3):
        val = palette[pm, ch] * light * 255.0
        out_rgb[e, r, c, ch] = np.uint8(min(max(val, 0.0), 255.0))



@nb.njit(cache=True, fastmath=True)
def _cast_pixel(
    k, ox, oy, oz, dx, dy, dz,
    dims, voxel_offset, material, instance, distance, full_material, full_instance,
    slab_offset, slab_top_material, slab_top_instance, slab_bottom_material, slab_bottom_instance,
    storey_floor, storey_ceiling, num_storeys,
):  # fmt: skip
    """First hit of one ray in house k, origin and direction in voxel units.

    Returns (t, material, instance, face, hx, hy, hz): t is the ray parameter (the camera
    z-depth when the direction's forward component is one voxel-size-scaled unit), face in
    0..5 for x+, x-, y+, y-, z+, z-, and the hit point in voxel units; material 0 on a miss.
    Inside a slab's layers (through a stairwell hole, or a camera on the stairs) the ray steps
    voxel by voxel against the full grid, so the hole's side faces are seen too.
    """
    X = dims[k, 0]
    Y = dims[k, 1]
    Z = dims[k, 2]
    voff = voxel_offset[k]
    soff = slab_offset[k]
    nst = num_storeys[k]
    inf = 1e30
    # Floor plane below the camera (rays going down) or ceiling plane above (rays going up).
    plane = 0
    if dy < 0.0:
        plane = 0
        for s in range(nst):
            if storey_floor[k, s] <= oy:
                plane = s
    elif dy > 0.0:
        plane = nst - 1
        for s in range(nst - 1, -1, -1):
            if storey_ceiling[k, s] > oy:
                plane = s
    t_plane = inf
    if dy < 0.0:
        t_plane = (storey_floor[k, plane] - oy) / dy
    elif dy > 0.0:
        t_plane = (storey_ceiling[k, plane] - oy) / dy
    inv_x = 1.0 / dx if dx != 0.0 else inf
    inv_y = 1.0 / dy if dy != 0.0 else inf
    inv_z = 1.0 / dz if dz != 0.0 else inf
    zone_end = -1.0  # ray parameter where the slab layers the ray is in end
    for s in range(nst - 1):
        if storey_ceiling[k, s] <= oy < storey_floor[k, s + 1]:
            zone_end = inf
            if dy < 0.0:
                zone_end = (storey_ceiling[k, s] - oy) * inv_y
            elif dy > 0.0:
                zone_end = (storey_floor[k, s + 1] - oy) * inv_y
    t = 0.0
    face = 2
    for _ in range(MAX_ITERATIONS):
        px = ox + t * dx
        py = oy + t * dy
        pz = oz + t * dz
        ix = int(math.floor(px))
        iy = int(math.floor(py))
        iz = int(math.floor(pz))
        if ix < 0 or iy < 0 or iz < 0 or ix >= X or iy >= Y or iz >= Z:
            return t, 0, 0, face, px, py, pz
        idx = voff + (ix * Y + iy) * Z + iz
        if t < zone_end:
            if full_material[idx] != 0:
                return t, full_material[idx], full_instance[idx], face, px, py, pz
            d = 1
        else:
            d = distance[idx]
        if d == 0:
            return t, material[idx], instance[idx], face, px, py, pz
        # Leave the empty cube [i - d + 1, i + d) around this voxel along each axis.
        tx = inf
        if dx > 0.0:
            tx = (ix + d - ox) * inv_x
        elif dx < 0.0:
            tx = (ix - d + 1 - ox) * inv_x
        ty = inf
        if dy > 0.0:
            ty = (iy + d - oy) * inv_y
        elif dy < 0.0:
            ty = (iy - d + 1 - oy) * inv_y
        tz = inf
        if dz > 0.0:
            tz = (iz + d - oz) * inv_z
        elif dz < 0.0:
            tz = (iz - d + 1 - oz) * inv_z
        tn = tx
        axis_face = 1 if dx > 0.0 else 0
        if ty < tn:
            tn = ty
            axis_face = 3 if dy > 0.0 else 2
        if tz < tn:
            tn = tz
            axis_face = 5 if dz > 0.0 else 4
        if tn < t_plane or t < zone_end:
            t = tn + _EPS
            face = axis_face
            continue
        # The ray reaches the slab plane: a floor or ceiling unless the slab has a hole here.
        hx = ox + t_plane * dx
        hz = oz + t_plane * dz
        jx = min(max(int(math.floor(hx)), 0), X - 1)
        jz = min(max(int(math.floor(hz)), 0), Z - 1)
        if dy < 0.0:
            sidx = soff + (plane * X + jx) * Z + jz
            m = slab_top_material[sidx]
            if m != 0:
                return t_plane, m, slab_top_instance[sidx], 2, hx, oy + t_plane * dy, hz
            if plane == 0:
                return t_plane, 0, 0, 2, hx, oy + t_plane * dy, hz
            zone_end = (storey_ceiling[k, plane - 1] - oy) * inv_y
            plane -= 1
            t = t_plane + _EPS
            t_plane = (storey_floor[k, plane] - oy) / dy
        else:
            sidx = soff + ((plane + 1) * X + jx) * Z + jz
            m = slab_bottom_material[sidx]
            if m != 0:
                return t_plane, m, slab_bottom_instance[sidx], 3, hx, oy + t_plane * dy, hz
            if plane == nst - 1:
                return t_plane, 0, 0, 3, hx, oy + t_plane * dy, hz
            zone_end = (storey_floor[k, plane + 1] - oy) * inv_y
            plane += 1
            t = t_plane + _EPS
            t_plane = (storey_ceiling[k, plane] - oy) / dy
        face = 2 if dy < 0.0 else 3
    return t, 0, 0, face, ox + t * dx, oy + t * dy, oz + t * dz


@nb.njit(parallel=True, cache=True, fastmath=True)
def _render_kernel(
    envs, house_index, cam_pos, yaw, pitch, focal, height, width,
    dims, voxel_offset, material, instance, distance, full_material, full_instance,
    slab_offset, slab_top_material, slab_top_instance, slab_bottom_material, slab_bottom_instance,
    storey_floor, storey_ceiling, num_storeys, origin, voxel_size,
    palette_offset, palette, texture, texture_frequency, face_shade,
    out_rgb, out_depth, out_inst,
):  # fmt: skip
    for row in nb.prange(envs.shape[0] * height):
        j = row // height
        r = row - j * height
        e = envs[j]
        k = house_index[e]
        vs = voxel_size[k]
        ox = (cam_pos[e, 0] - origin[k, 0]) / vs
        oy = (cam_pos[e, 1] - origin[k, 1]) / vs
        oz = (cam_pos[e, 2] - origin[k, 2]) / vs
        sy, cy = math.sin(yaw[e]), math.cos(yaw[e])
        sp, cp = math.sin(pitch[e]), math.cos(pitch[e])
        # Habitat frame: yaw about +y, forward -z at yaw 0; pitch > 0 looks up.
        fx, fy, fz = -sy * cp, sp, -cy * cp
        ux, uy, uz = sy * sp, cp, cy * sp
        rx, rz = cy, -sy
        v = (0.5 * height - r - 0.5) / focal
        pal0 = palette_offset[k]
        for c in range(width):
            u = (c + 0.5 - 0.5 * width) / focal
            dx = (fx + u * rx + v * ux) / vs
            dy = (fy + v * uy) / vs
            dz = (fz + u * rz + v * uz) / vs
            t, m, inst, face, hx, hy, hz = _cast_pixel(
                k, ox, oy, oz, dx, dy, dz,
                dims, voxel_offset, material, instance, distance, full_material, full_instance,
                slab_offset, slab_top_material, slab_top_instance,
                slab_bottom_material, slab_bottom_instance,
                storey_floor, storey_ceiling, num_storeys,
            )  # fmt: skip
            out_depth[e, r, c] = t
            out_inst[e, r, c] = inst
            if m == 0:
                out_rgb[e, r, c, 0] = 0
                out_rgb[e, r, c, 1] = 0
                out_rgb[e, r, c, 2] = 0
                continue
            _shade(
                out_rgb, e, r, c, pal0 + m, face, hx * vs, hy * vs, hz * vs,
                int(math.floor(hx)), int(math.floor(hy)), int(math.floor(hz)), t,
                palette, texture, texture_frequency, face_shade,
            )  # fmt: skip


def focal_length(width: int, hfov_deg: float = HFOV_DEG) -> float:
    """Pinhole focal length in pixels for a horizontal field of view."""
    return 0.5 * width / math.tan(math.radians(hfov_deg) / 2.0)


def normalise_depth(depth: np.ndarray) -> np.ndarray:
    """Habitat's normalised depth: clip to [0.5, 5] m, then map to [0, 1]."""
    return (np.clip(depth, DEPTH_MIN, DEPTH_MAX) - DEPTH_MIN) / (DEPTH_MAX - DEPTH_MIN)


class Renderer:
    """Renders batches of camera poses in a WorldBank into preallocated output arrays."""

    def __init__(self, bank: WorldBank, height: int, width: int, hfov_deg: float = HFOV_DEG):
        if height < 1 or width < 1:
            raise ValueError(f"resolution must be positive, got {height}x{width}")
        if not 0.0 < hfov_deg < 180.0:
            raise ValueError(f"hfov must be in (0, 180) degrees, got {hfov_deg}")
        self.bank = bank
        self.height, self.width = int(height), int(width)
        self.focal = focal_length(self.width, hfov_deg)
        self.face_shade = _FACE_SHADE

    def render(
        self,
        house_index: np.ndarray,
        cam_pos: np.ndarray,
        yaw: np.ndarray,
        pitch: np.ndarray,
        out: dict[str, np.ndarray] | None = None,
        method: str = "auto",
    ) -> dict[str, np.ndarray]:
        """Render N cameras: world positions (N, 3), yaw and pitch (N,) in radians.

        Returns `rgb` uint8 (N, H, W, 3), `depth` float32 metres (N, H, W, camera z-depth) and
        `instance` int32 (N, H, W). Pass `out` from an earlier call to reuse its buffers.
        `method`: "auto" renders level cameras column by column (render_columns) and tilted
        ones pixel by pixel; "pixel" or "columns" forces one (columns needs pitch 0).
        """
        from pirlnav.sim.render_columns import render_level

        if method not in ("auto", "pixel", "columns"):
            raise ValueError(f"unknown render method {method!r}")
        n = len(house_index)
        shape = (n, self.height, self.width)
        if out is None or out["depth"].shape != shape:
            out = {
                "rgb": np.empty(shape + (3,), np.uint8),
                "depth": np.empty(shape, np.float32),
                "instance": np.empty(shape, np.int32),
            }
        house_index = np.ascontiguousarray(house_index, np.int64)
        cam_pos = np.ascontiguousarray(cam_pos, np.float64)
        yaw = np.ascontiguousarray(yaw, np.float64)
        pitch = np.ascontiguousarray(pitch, np.float64)
        level = pitch == 0.0 if method == "auto" else np.full(n, method == "columns")
        if method == "columns" and np.any(pitch != 0.0):
            raise ValueError("the column renderer needs level cameras (pitch 0)")
        if level.any():
            render_level(self, np.flatnonzero(level), house_index, cam_pos, yaw, out)
        if level.all():
            return out
        b = self.bank
        _render_kernel(
            np.flatnonzero(~level), house_index, cam_pos, yaw, pitch,
            self.focal, self.height, self.width,
            b.dims, b.voxel_offset, b.material, b.instance, b.distance, b.full_material,
            b.full_instance, b.slab_offset, b.slab_top_material, b.slab_top_instance,
            b.slab_bottom_material, b.slab_bottom_instance,
            b.storey_floor, b.storey_ceiling, b.num_storeys, b.origin, b.voxel_size,
            b.palette_offset, b.palette, b.texture, b.texture_frequency, _FACE_SHADE,
            out["rgb"], out["depth"], out["instance"],
        )  # fmt: skip
        return out


@nb.njit(parallel=True, cache=True)
def _rays_kernel(
    k, origins, directions,
    dims, voxel_offset, material, instance, distance, full_material, full_instance,
    slab_offset, slab_top_material, slab_top_instance, slab_bottom_material, slab_bottom_instance,
    storey_floor, storey_ceiling, num_storeys, origin, voxel_size,
    out_t, out_inst,
):  # fmt: skip
    vs = voxel_size[k]
    for i in nb.prange(origins.shape[0]):
        t, m, inst, face, hx, hy, hz = _cast_pixel(
            k,
            (origins[i, 0] - origin[k, 0]) / vs,
            (origins[i, 1] - origin[k, 1]) / vs,
            (origins[i, 2] - origin[k, 2]) / vs,
            directions[i, 0] / vs, directions[i, 1] / vs, directions[i, 2] / vs,
            dims, voxel_offset, material, instance, distance, full_material, full_instance,
            slab_offset, slab_top_material, slab_top_instance,
            slab_bottom_material, slab_bottom_instance,
            storey_floor, storey_ceiling, num_storeys,
        )  # fmt: skip
        out_t[i] = t
        out_inst[i] = inst


def cast_rays(
    bank: WorldBank, house: int, origins: np.ndarray, directions: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """First hits of rays in one house: (t, instance id) with hit = origin + t * direction."""
    n = len(origins)
    out_t = np.empty(n, np.float64)
    out_inst = np.empty(n, np.int32)
    b = bank
    _rays_kernel(
        int(house),
        np.ascontiguousarray(origins, np.float64),
        np.ascontiguousarray(directions, np.float64),
        b.dims, b.voxel_offset, b.material, b.instance, b.distance, b.full_material,
        b.full_instance, b.slab_offset, b.slab_top_material, b.slab_top_instance,
        b.slab_bottom_material, b.slab_bottom_instance,
        b.storey_floor, b.storey_ceiling, b.num_storeys, b.origin, b.voxel_size,
        out_t, out_inst,
    )  # fmt: skip
    return out_t, out_inst
