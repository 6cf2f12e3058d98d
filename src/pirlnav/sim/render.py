"""Batched RGB-D-semantic rendering of a WorldBank (the kernels are in sim/kernels.py).

One call renders every environment of a batch: level cameras with the column-coherent
caster, tilted ones with the per-pixel caster; both give the same images.
"""

from __future__ import annotations

import math

import numpy as np

from pirlnav.config import SimConfig
from pirlnav.sim.kernels import (
    FACE_SHADE,
    columns_kernel,
    normalise_depth_inplace,
    pixel_kernel,
    rays_kernel,
)
from pirlnav.sim.world import WorldBank


def focal_length(width: int, hfov_deg: float = SimConfig.hfov) -> float:
    """Pinhole focal length in pixels for a horizontal field of view."""
    return 0.5 * width / math.tan(math.radians(hfov_deg) / 2.0)


def normalise_depth(
    depth: np.ndarray, lo: float = SimConfig.depth_min, hi: float = SimConfig.depth_max
) -> np.ndarray:
    """Habitat's normalised depth: clip to [lo, hi] m, then map to [0, 1] (a float32 copy; the
    env applies the same kernel in place)."""
    out = np.array(depth, np.float32)
    normalise_depth_inplace(out, lo, hi)
    return out


class Renderer:
    """Renders batches of camera poses in a WorldBank into preallocated output arrays."""

    def __init__(self, bank: WorldBank, height: int, width: int, hfov_deg: float = SimConfig.hfov):
        if height < 1 or width < 1:
            raise ValueError(f"resolution must be positive, got {height}x{width}")
        if not 0.0 < hfov_deg < 180.0:
            raise ValueError(f"hfov must be in (0, 180) degrees, got {hfov_deg}")
        self.bank = bank
        self.height, self.width = int(height), int(width)
        self.focal = focal_length(self.width, hfov_deg)
        self.face_shade = FACE_SHADE
        # Row r's ray rises row_v[r] per unit of z-depth (level camera); row_inv = 1 / row_v.
        self.row_v = (0.5 * self.height - 0.5 - np.arange(self.height)) / self.focal
        safe = np.where(self.row_v != 0.0, self.row_v, 1.0)
        self.row_inv = np.where(self.row_v != 0.0, 1.0 / safe, 1e30)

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
        `method`: "auto" renders level cameras column by column and tilted
        ones pixel by pixel; "pixel" or "columns" forces one (columns needs pitch 0).
        """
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
        pixel_kernel(
            np.flatnonzero(~level),
            house_index,
            cam_pos,
            yaw,
            pitch,
            self.focal,
            self.height,
            self.width,
            b.dims,
            b.voxel_offset,
            b.material,
            b.instance,
            b.distance,
            b.full_material,
            b.full_instance,
            b.slab_offset,
            b.slab_top_material,
            b.slab_top_instance,
            b.slab_bottom_material,
            b.slab_bottom_instance,
            b.storey_floor,
            b.storey_ceiling,
            b.num_storeys,
            b.origin,
            b.voxel_size,
            b.palette_offset,
            b.palette,
            b.texture,
            b.texture_frequency,
            FACE_SHADE,
            out["rgb"],
            out["depth"],
            out["instance"],
        )
        return out


def cast_rays(
    bank: WorldBank, house: int, origins: np.ndarray, directions: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """First hits of rays in one house: (t, instance id) with hit = origin + t * direction."""
    n = len(origins)
    out_t = np.empty(n, np.float64)
    out_inst = np.empty(n, np.int32)
    b = bank
    rays_kernel(
        int(house),
        np.ascontiguousarray(origins, np.float64),
        np.ascontiguousarray(directions, np.float64),
        b.dims,
        b.voxel_offset,
        b.material,
        b.instance,
        b.distance,
        b.full_material,
        b.full_instance,
        b.slab_offset,
        b.slab_top_material,
        b.slab_top_instance,
        b.slab_bottom_material,
        b.slab_bottom_instance,
        b.storey_floor,
        b.storey_ceiling,
        b.num_storeys,
        b.origin,
        b.voxel_size,
        out_t,
        out_inst,
    )
    return out_t, out_inst


def render_level(renderer: Renderer, envs: np.ndarray, house_index, cam_pos, yaw, out) -> None:
    """Render the level cameras `envs` of a batch into `out` (see Renderer.render)."""
    b = renderer.bank
    columns_kernel(
        envs,
        house_index,
        cam_pos,
        yaw,
        renderer.focal,
        renderer.height,
        renderer.width,
        b.dims,
        b.voxel_offset,
        b.full_material,
        b.full_instance,
        b.run_base,
        b.run_offset,
        b.run_lo,
        b.run_hi,
        b.column_skip,
        b.storey_floor,
        b.storey_ceiling,
        b.num_storeys,
        b.origin,
        b.voxel_size,
        b.palette_offset,
        b.palette,
        b.texture,
        b.texture_frequency,
        renderer.face_shade,
        renderer.row_v,
        renderer.row_inv,
        out["rgb"],
        out["depth"],
        out["instance"],
    )
