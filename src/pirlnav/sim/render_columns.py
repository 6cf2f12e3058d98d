"""Column-coherent rendering for level cameras (pitch 0), the common case.

With no pitch, every ray of an image column lies in one vertical plane and shares one
horizontal direction, so one 2D DDA over the grid's (x, z) columns serves the whole image
column: in each grid column crossed between ray parameters l0 and l1, each vertical solid run
[a, b) resolves exactly the rows whose ray meets it there (its front face at l0, or its top or
bottom face inside the column). A row is resolved once, by the nearest run, so the work is
the grid columns crossed plus about one visit per pixel, instead of a 3D march per pixel.
Output is identical in meaning to `render._render_kernel` (z-depth, instance, shaded RGB).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from pirlnav.sim.render import _shade


@nb.njit(cache=True, fastmath=True, inline="always")
def _write_hit(
    e, r, c, lam, face, k, ix, iy, iz, px, py, pz,
    dims, voxel_offset, full_material, full_instance, origin, vs,
    palette_offset, palette, texture, texture_frequency, face_shade,
    out_rgb, out_depth, out_inst,
):  # fmt: skip
    Y = dims[k, 1]
    Z = dims[k, 2]
    idx = voxel_offset[k] + (ix * Y + iy) * Z + iz
    out_depth[e, r, c] = lam
    out_inst[e, r, c] = full_instance[idx]
    _shade(
        out_rgb, e, r, c, palette_offset[k] + full_material[idx], face,
        origin[k, 0] + px * vs, origin[k, 1] + py * vs, origin[k, 2] + pz * vs,
        ix, iy, iz, lam, palette, texture, texture_frequency, face_shade,
    )  # fmt: skip


@nb.njit(parallel=True, cache=True, fastmath=True)
def _columns_kernel(
    envs, house_index, cam_pos, yaw, focal, height, width,
    dims, voxel_offset, full_material, full_instance, run_base, run_offset, run_lo, run_hi,
    column_skip, storey_floor, storey_ceiling, num_storeys,
    origin, voxel_size, palette_offset, palette, texture, texture_frequency, face_shade,
    row_v, row_inv, out_rgb, out_depth, out_inst,
):  # fmt: skip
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
            if d > 0 and fl >= 0 and (
                oy + l0 * row_v[lo] * inv_vs < ce and oy + l0 * row_v[hi] * inv_vs >= fl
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
                            e, r, c, lam, 2 + plane, k, jx, yp - 1 + plane, jz, px, yp, pz,
                            dims, voxel_offset, full_material, full_instance, origin, vs,
                            palette_offset, palette, texture, texture_frequency, face_shade,
                            out_rgb, out_depth, out_inst,
                        )  # fmt: skip
                while lo <= hi and out_depth[e, lo, c] >= 0.0:
                    lo += 1
                while hi >= lo and out_depth[e, hi, c] >= 0.0:
                    hi -= 1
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
                            e, r, c, l0, face, k, ix, iy, iz, ox + l0 * hx, y0, oz + l0 * hz,
                            dims, voxel_offset, full_material, full_instance, origin, vs,
                            palette_offset, palette, texture, texture_frequency, face_shade,
                            out_rgb, out_depth, out_inst,
                        )  # fmt: skip
                    elif y0 >= b and dyl < 0.0:
                        lam = (b - oy) * vs * row_inv[r]
                        if lam <= l1:
                            _write_hit(
                                e, r, c, lam, 2, k, ix, b - 1, iz, ox + lam * hx, b, oz + lam * hz,
                                dims, voxel_offset, full_material, full_instance, origin, vs,
                                palette_offset, palette, texture, texture_frequency, face_shade,
                                out_rgb, out_depth, out_inst,
                            )  # fmt: skip
                    elif y0 < a and dyl > 0.0:
                        lam = (a - oy) * vs * row_inv[r]
                        if lam <= l1:
                            _write_hit(
                                e, r, c, lam, 3, k, ix, a, iz, ox + lam * hx, a, oz + lam * hz,
                                dims, voxel_offset, full_material, full_instance, origin, vs,
                                palette_offset, palette, texture, texture_frequency, face_shade,
                                out_rgb, out_depth, out_inst,
                            )  # fmt: skip
                while lo <= hi and out_depth[e, lo, c] >= 0.0:
                    lo += 1
                while hi >= lo and out_depth[e, hi, c] >= 0.0:
                    hi -= 1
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


def render_level(renderer, envs: np.ndarray, house_index, cam_pos, yaw, out) -> None:
    """Render the level cameras `envs` of a batch into `out` (see Renderer.render)."""
    b = renderer.bank
    row_v = (0.5 * renderer.height - 0.5 - np.arange(renderer.height)) / renderer.focal
    with np.errstate(divide="ignore"):
        row_inv = np.where(row_v != 0.0, 1.0 / np.where(row_v != 0.0, row_v, 1.0), 1e30)
    _columns_kernel(
        envs, house_index, cam_pos, yaw, renderer.focal, renderer.height, renderer.width,
        b.dims, b.voxel_offset, b.full_material, b.full_instance, b.run_base, b.run_offset,
        b.run_lo, b.run_hi, b.column_skip, b.storey_floor, b.storey_ceiling, b.num_storeys,
        b.origin, b.voxel_size, b.palette_offset, b.palette, b.texture,
        b.texture_frequency, renderer.face_shade, row_v, row_inv, out["rgb"], out["depth"],
        out["instance"],
    )  # fmt: skip
