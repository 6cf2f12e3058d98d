"""Every numba kernel of the renderer, in one file.

They share the shading code, and numba's on-disk cache only notices edits to the file a
kernel is defined in: kept together, an edit anywhere here recompiles all of them.

Two casters give identical images. `pixel_kernel` marches each pixel's ray through the
voxels, skipping empty space through the chessboard distance field (it leaves the largest
empty cube around its voxel in one step) and meeting floor and ceiling slabs analytically at
their planes. `columns_kernel` serves level cameras (pitch 0), the common case: there
every ray of an image column lies in one vertical plane and shares one horizontal
direction, so one 2D DDA over the grid's (x, z) columns serves the whole image
column: in each grid column crossed between ray parameters l0 and l1, each vertical solid run
[a, b) resolves exactly the rows whose ray meets it there (its front face at l0, or its top or
bottom face inside the column). A row is resolved once, by the nearest run, so the work is
the grid columns crossed plus about one visit per pixel, instead of a 3D march per pixel.
All kernels are scalar code over flat arrays, so the same source can be compiled for CUDA.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

MAX_ITERATIONS = 1024
_EPS = 1e-7

# Lambert-like constants per face (x+, x-, y+, y-, z+, z-): light from above, slightly +x +z.
FACE_SHADE = np.array([0.86, 0.72, 1.0, 0.58, 0.79, 0.66], np.float32)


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
    out_rgb,
    e,
    r,
    c,
    pm,
    face,
    wx,
    wy,
    wz,
    ix,
    iy,
    iz,
    t,
    palette,
    texture,
    texture_frequency,
    face_shade,
):
    """Write the colour of a hit: material pm's colour x texture x face light x distance."""
    if face < 2:
        tu, tv = wz, wy
    elif face < 4:
        tu, tv = wx, wz
    else:
        tu, tv = wx, wy
    tex = _texture(texture[pm], texture_frequency[pm], tu, tv, ix, iy, iz)
    # Every factor is in [0, 1] (the bank clips the palette), so no clamping is needed.
    light = 255.0 * face_shade[face] * tex / (1.0 + 0.035 * t)
    out_rgb[e, r, c, 0] = np.uint8(palette[pm, 0] * light)
    out_rgb[e, r, c, 1] = np.uint8(palette[pm, 1] * light)
    out_rgb[e, r, c, 2] = np.uint8(palette[pm, 2] * light)


# Inlined: called per pixel, the call and its 7-tuple return cost ~40% of a tilted frame.
@nb.njit(cache=True, fastmath=True, inline="always")
def _cast_pixel(
    k,
    ox,
    oy,
    oz,
    dx,
    dy,
    dz,
    dims,
    voxel_offset,
    material,
    instance,
    distance,
    full_material,
    full_instance,
    slab_offset,
    slab_top_material,
    slab_top_instance,
    slab_bottom_material,
    slab_bottom_instance,
    storey_floor,
    storey_ceiling,
    num_storeys,
):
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
def pixel_kernel(
    envs,
    house_index,
    cam_pos,
    yaw,
    pitch,
    focal,
    height,
    width,
    dims,
    voxel_offset,
    material,
    instance,
    distance,
    full_material,
    full_instance,
    slab_offset,
    slab_top_material,
    slab_top_instance,
    slab_bottom_material,
    slab_bottom_instance,
    storey_floor,
    storey_ceiling,
    num_storeys,
    origin,
    voxel_size,
    palette_offset,
    palette,
    texture,
    texture_frequency,
    face_shade,
    out_rgb,
    out_depth,
    out_inst,
):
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
                k,
                ox,
                oy,
                oz,
                dx,
                dy,
                dz,
                dims,
                voxel_offset,
                material,
                instance,
                distance,
                full_material,
                full_instance,
                slab_offset,
                slab_top_material,
                slab_top_instance,
                slab_bottom_material,
                slab_bottom_instance,
                storey_floor,
                storey_ceiling,
                num_storeys,
            )
            out_depth[e, r, c] = t
            out_inst[e, r, c] = inst
            if m == 0:
                out_rgb[e, r, c, 0] = 0
                out_rgb[e, r, c, 1] = 0
                out_rgb[e, r, c, 2] = 0
                continue
            _shade(
                out_rgb,
                e,
                r,
                c,
                pal0 + m,
                face,
                hx * vs,
                hy * vs,
                hz * vs,
                int(math.floor(hx)),
                int(math.floor(hy)),
                int(math.floor(hz)),
                t,
                palette,
                texture,
                texture_frequency,
                face_shade,
            )


@nb.njit(parallel=True, cache=True)
def rays_kernel(
    k,
    origins,
    directions,
    dims,
    voxel_offset,
    material,
    instance,
    distance,
    full_material,
    full_instance,
    slab_offset,
    slab_top_material,
    slab_top_instance,
    slab_bottom_material,
    slab_bottom_instance,
    storey_floor,
    storey_ceiling,
    num_storeys,
    origin,
    voxel_size,
    out_t,
    out_inst,
):
    vs = voxel_size[k]
    for i in nb.prange(origins.shape[0]):
        t, m, inst, face, hx, hy, hz = _cast_pixel(
            k,
            (origins[i, 0] - origin[k, 0]) / vs,
            (origins[i, 1] - origin[k, 1]) / vs,
            (origins[i, 2] - origin[k, 2]) / vs,
            directions[i, 0] / vs,
            directions[i, 1] / vs,
            directions[i, 2] / vs,
            dims,
            voxel_offset,
            material,
            instance,
            distance,
            full_material,
            full_instance,
            slab_offset,
            slab_top_material,
            slab_top_instance,
            slab_bottom_material,
            slab_bottom_instance,
            storey_floor,
            storey_ceiling,
            num_storeys,
        )
        out_t[i] = t
        out_inst[i] = inst


@nb.njit(cache=True, fastmath=True, inline="always")
def _write_hit(
    e,
    r,
    c,
    lam,
    face,
    k,
    ix,
    iy,
    iz,
    px,
    py,
    pz,
    dims,
    voxel_offset,
    full_material,
    full_instance,
    origin,
    vs,
    palette_offset,
    palette,
    texture,
    texture_frequency,
    face_shade,
    out_rgb,
    out_depth,
    out_inst,
):
    Y = dims[k, 1]
    Z = dims[k, 2]
    idx = voxel_offset[k] + (ix * Y + iy) * Z + iz
    out_depth[e, r, c] = lam
    out_inst[e, r, c] = full_instance[idx]
    _shade(
        out_rgb,
        e,
        r,
        c,
        palette_offset[k] + full_material[idx],
        face,
        origin[k, 0] + px * vs,
        origin[k, 1] + py * vs,
        origin[k, 2] + pz * vs,
        ix,
        iy,
        iz,
        lam,
        palette,
        texture,
        texture_frequency,
        face_shade,
    )


@nb.njit(cache=True, inline="always")
def _unresolved_bounds(out_depth, e, c, lo, hi):
    """Narrow [lo, hi] to the first and last rows of image column c not yet resolved."""
    while lo <= hi and out_depth[e, lo, c] >= 0.0:
        lo += 1
    while hi >= lo and out_depth[e, hi, c] >= 0.0:
        hi -= 1
    return lo, hi


@nb.njit(parallel=True, cache=True, fastmath=True)
def columns_kernel(
    envs,
    house_index,
    cam_pos,
    yaw,
    focal,
    height,
    width,
    dims,
    voxel_offset,
    full_material,
    full_instance,
    run_base,
    run_offset,
    run_lo,
    run_hi,
    column_skip,
    storey_floor,
    storey_ceiling,
    num_storeys,
    origin,
    voxel_size,
    palette_offset,
    palette,
    texture,
    texture_frequency,
    face_shade,
    row_v,
    row_inv,
    out_rgb,
    out_depth,
    out_inst,
):
    inf = 1e30
    c0 = 0.5 * height - 0.5  # row r looks along v = (c0 - r) / focal
    for job in nb.prange(envs.shape[0] * width):
        j = job // width
        c = job - j * width
        e = envs[j]
        k = house_index[e]
        vs = voxel_size[k]
        inv_vs = 1.0 / vs
        X = dims[k, 0]
        Z = dims[k, 2]
        ox = (cam_pos[e, 0] - origin[k, 0]) / vs
        oy = (cam_pos[e, 1] - origin[k, 1]) / vs
        oz = (cam_pos[e, 2] - origin[k, 2]) / vs
        sy, cy = math.sin(yaw[e]), math.cos(yaw[e])
        u = (c + 0.5 - 0.5 * width) / focal
        hx = (-sy + u * cy) / vs  # horizontal ray direction, voxels per unit z-depth
        hz = (-cy - u * sy) / vs
        for r in range(height):
            out_depth[e, r, c] = -1.0
        lo, hi = 0, height - 1
        ix = int(math.floor(ox))
        iz = int(math.floor(oz))
        step_x = 1 if hx > 0.0 else -1
        step_z = 1 if hz > 0.0 else -1
        tdx = abs(1.0 / hx) if hx != 0.0 else inf
        tdz = abs(1.0 / hz) if hz != 0.0 else inf
        tmx = inf
        if hx > 0.0:
            tmx = (ix + 1 - ox) / hx
        elif hx < 0.0:
            tmx = (ix - ox) / hx
        tmz = inf
        if hz > 0.0:
            tmz = (iz + 1 - oz) / hz
        elif hz < 0.0:
            tmz = (iz - oz) / hz
        # Bare columns (only the slabs) can be crossed in bulk when the eye is in a storey's
        # clear space: there a ray can only meet that storey's floor or ceiling plane.
        fl, ce = -1, -1
        for s in range(num_storeys[k]):
            if storey_floor[k, s] <= oy < storey_ceiling[k, s]:
                fl, ce = storey_floor[k, s], storey_ceiling[k, s]
        l0 = 1e-6
        face = 2
        while 0 <= ix < X and 0 <= iz < Z:
            l1 = min(tmx, tmz)
            col = run_base[k] + ix * Z + iz
            d = column_skip[col]
            # Every unresolved ray must still be inside the camera's storey (not below its
            # floor after dropping through a stairwell), rows lo..hi bounding their heights.
            if (
                d > 0
                and fl >= 0
                and (oy + l0 * row_v[lo] * inv_vs < ce and oy + l0 * row_v[hi] * inv_vs >= fl)
            ):
                # Leave the square of bare columns [i - d + 1, i + d) around this one.
                ex = inf
                if hx > 0.0:
                    ex = (ix + d - ox) / hx
                elif hx < 0.0:
                    ex = (ix - d + 1 - ox) / hx
                ez = inf
                if hz > 0.0:
                    ez = (iz + d - oz) / hz
                elif hz < 0.0:
                    ez = (iz - d + 1 - oz) / hz
                l_exit = min(ex, ez)
                for plane in range(2):
                    yp = fl if plane == 0 else ce
                    # rows whose floor (or ceiling) hit lies in [l0, l_exit)
                    ra = c0 - (yp - oy) / l0 * focal * vs
                    rb = c0 - (yp - oy) / l_exit * focal * vs
                    r0 = max(lo, int(math.floor(min(ra, rb))))
                    r1 = min(hi, int(math.ceil(max(ra, rb))))
                    for r in range(r0, r1 + 1):
                        if out_depth[e, r, c] >= 0.0:
                            continue
                        dyl = row_v[r] * inv_vs
                        if (plane == 0 and dyl >= 0.0) or (plane == 1 and dyl <= 0.0):
                            continue
                        lam = (yp - oy) * vs * row_inv[r]
                        if lam < l0 or lam >= l_exit:
                            continue
                        px = ox + lam * hx
                        pz = oz + lam * hz
                        jx = min(max(int(math.floor(px)), ix - d + 1), ix + d - 1)
                        jz = min(max(int(math.floor(pz)), iz - d + 1), iz + d - 1)
                        _write_hit(
                            e,
                            r,
                            c,
                            lam,
                            2 + plane,
                            k,
                            jx,
                            yp - 1 + plane,
                            jz,
                            px,
                            yp,
                            pz,
                            dims,
                            voxel_offset,
                            full_material,
                            full_instance,
                            origin,
                            vs,
                            palette_offset,
                            palette,
                            texture,
                            texture_frequency,
                            face_shade,
                            out_rgb,
                            out_depth,
                            out_inst,
                        )
                lo, hi = _unresolved_bounds(out_depth, e, c, lo, hi)
                if lo > hi:
                    break
                # Restart the 2D DDA in the column just past the square.
                if ex < ez:
                    ix = ix + d if hx > 0.0 else ix - d
                    iz = int(math.floor(oz + l_exit * hz))
                    face = 1 if hx > 0.0 else 0
                else:
                    iz = iz + d if hz > 0.0 else iz - d
                    ix = int(math.floor(ox + l_exit * hx))
                    face = 5 if hz > 0.0 else 4
                l0 = l_exit
                tmx = inf
                if hx > 0.0:
                    tmx = (ix + 1 - ox) / hx
                elif hx < 0.0:
                    tmx = (ix - ox) / hx
                tmz = inf
                if hz > 0.0:
                    tmz = (iz + 1 - oz) / hz
                elif hz < 0.0:
                    tmz = (iz - oz) / hz
                continue
            inv0, inv1 = 1.0 / l0, 1.0 / l1
            for q in range(run_offset[col], run_offset[col + 1]):
                a = run_lo[q]
                b = run_hi[q]
                va = (a - oy) * vs
                vb = (b - oy) * vs
                # Rows whose segment [y(l0), y(l1)] can meet [a, b), then an exact test per row.
                vmin = min(va * inv0, va * inv1)
                vmax = max(vb * inv0, vb * inv1)
                r0 = max(lo, int(math.floor(c0 - vmax * focal)))
                r1 = min(hi, int(math.ceil(c0 - vmin * focal)))
                for r in range(r0, r1 + 1):
                    if out_depth[e, r, c] >= 0.0:
                        continue
                    dyl = row_v[r] * inv_vs
                    y0 = oy + l0 * dyl
                    if a <= y0 < b:
                        iy = min(max(int(math.floor(y0)), a), b - 1)
                        _write_hit(
                            e,
                            r,
                            c,
                            l0,
                            face,
                            k,
                            ix,
                            iy,
                            iz,
                            ox + l0 * hx,
                            y0,
                            oz + l0 * hz,
                            dims,
                            voxel_offset,
                            full_material,
                            full_instance,
                            origin,
                            vs,
                            palette_offset,
                            palette,
                            texture,
                            texture_frequency,
                            face_shade,
                            out_rgb,
                            out_depth,
                            out_inst,
                        )
                    elif y0 >= b and dyl < 0.0:
                        lam = (b - oy) * vs * row_inv[r]
                        if lam <= l1:
                            _write_hit(
                                e,
                                r,
                                c,
                                lam,
                                2,
                                k,
                                ix,
                                b - 1,
                                iz,
                                ox + lam * hx,
                                b,
                                oz + lam * hz,
                                dims,
                                voxel_offset,
                                full_material,
                                full_instance,
                                origin,
                                vs,
                                palette_offset,
                                palette,
                                texture,
                                texture_frequency,
                                face_shade,
                                out_rgb,
                                out_depth,
                                out_inst,
                            )
                    elif y0 < a and dyl > 0.0:
                        lam = (a - oy) * vs * row_inv[r]
                        if lam <= l1:
                            _write_hit(
                                e,
                                r,
                                c,
                                lam,
                                3,
                                k,
                                ix,
                                a,
                                iz,
                                ox + lam * hx,
                                a,
                                oz + lam * hz,
                                dims,
                                voxel_offset,
                                full_material,
                                full_instance,
                                origin,
                                vs,
                                palette_offset,
                                palette,
                                texture,
                                texture_frequency,
                                face_shade,
                                out_rgb,
                                out_depth,
                                out_inst,
                            )
                lo, hi = _unresolved_bounds(out_depth, e, c, lo, hi)
            if lo > hi:
                break
            if tmx < tmz:
                ix += step_x
                l0 = tmx
                tmx += tdx
                face = 1 if step_x > 0 else 0
            else:
                iz += step_z
                l0 = tmz
                tmz += tdz
                face = 5 if step_z > 0 else 4
        for r in range(lo, hi + 1):
            if out_depth[e, r, c] < 0.0:  # left the grid: nothing was hit
                out_depth[e, r, c] = l0
                out_inst[e, r, c] = 0
                for ch in range(3):
                    out_rgb[e, r, c, ch] = 0


@nb.njit(parallel=True, cache=True, fastmath=True)
def normalise_depth_inplace(depth, lo, hi):
    """Habitat's normalised depth in place: clip to [lo, hi], then map to [0, 1]."""
    flat = depth.reshape(-1)
    scale = 1.0 / (hi - lo)
    for i in nb.prange(flat.shape[0]):
        flat[i] = (min(max(flat[i], lo), hi) - lo) * scale
