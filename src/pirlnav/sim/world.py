"""A bank of houses packed into flat arrays for the batched renderer.

Every house of the bank lives in the same flat arrays at its own offset, so one kernel call
renders environments in different houses, and the same arrays can be copied once to a GPU.
Floor and ceiling slabs are taken out of the voxel grid and kept as 2D maps: rays meet them
analytically at their planes, so empty-space skipping is not slowed near the floor.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from pirlnav.sim.categories import CATEGORY_ID
from pirlnav.sim.house import House

MAX_STOREYS = 4


@dataclass(frozen=True, eq=False)
class WorldBank:
    """K houses packed for rendering: voxel grids without slabs, distance fields, slab maps."""

    dims: np.ndarray
    """int64[K, 3]: (X, Y, Z) of each house."""
    voxel_offset: np.ndarray
    """int64[K]: start of each house in the flat voxel arrays (index = off + (x*Y + y)*Z + z)."""
    material: np.ndarray
    """uint16[sum X*Y*Z]: palette index (house-local), slabs removed, 0 = empty."""
    instance: np.ndarray
    """int32[sum X*Y*Z]: instance id, 0 = empty."""
    distance: np.ndarray
    """uint8[sum X*Y*Z]: chessboard distance in voxels to the nearest solid voxel, 0 = solid."""
    slab_offset: np.ndarray
    """int64[K]: start of each house in the flat slab arrays (index = off + (s*X + x)*Z + z)."""
    slab_top_material: np.ndarray
    """uint16[...]: material seen from above on slab s (the floor of storey s), 0 = hole."""
    slab_top_instance: np.ndarray
    """int32[...]: instance seen from above on slab s."""
    slab_bottom_material: np.ndarray
    """uint16[...]: material seen from below on slab s + 1 (the ceiling of storey s), 0 = hole."""
    slab_bottom_instance: np.ndarray
    """int32[...]: instance seen from below."""
    storey_floor: np.ndarray
    """int64[K, MAX_STOREYS]: voxel y of the walking plane of each storey (-1 past the last)."""
    storey_ceiling: np.ndarray
    """int64[K, MAX_STOREYS]: voxel y of the ceiling plane of each storey (-1 past the last)."""
    num_storeys: np.ndarray
    """int64[K]."""
    origin: np.ndarray
    """float64[K, 3]: world position of voxel (0, 0, 0)'s min corner."""
    voxel_size: np.ndarray
    """float64[K]."""
    full_material: np.ndarray
    """uint16[sum X*Y*Z]: palette index with slabs, laid out like `material`."""
    full_instance: np.ndarray
    """int32[sum X*Y*Z]: instance id with slabs."""
    run_base: np.ndarray
    """int64[K]: start of each house's X*Z+1 column entries in `run_offset`."""
    run_offset: np.ndarray
    """int64[sum (X*Z+1)]: column (x, z)'s solid runs are run_lo/hi[run_offset[b + x*Z + z] :
    run_offset[b + x*Z + z + 1]], bottom to top (slabs included)."""
    column_skip: np.ndarray
    """uint8[sum (X*Z+1)], indexed like run_offset: chessboard distance (columns) to the nearest
    column holding more than the bare floor and ceiling slabs; 0 for such a column."""
    run_lo: np.ndarray
    """int32[R]: first voxel y of each solid run."""
    run_hi: np.ndarray
    """int32[R]: one past the last voxel y of each solid run."""
    palette_offset: np.ndarray
    """int64[K]: start of each house's materials in the flat palette arrays."""
    palette: np.ndarray
    """float32[sum M, 3]."""
    texture: np.ndarray
    """int8[sum M]."""
    texture_frequency: np.ndarray
    """float32[sum M]: 1 / texture period (per metre), so kernels multiply."""

    @property
    def num_houses(self) -> int:
        """K."""
        return int(len(self.dims))


def _slab_layers(house: House) -> np.ndarray:
    """Boolean[Y]: which voxel layers belong to floor/ceiling slabs."""
    layers = np.zeros(house.shape[1], dtype=bool)
    layers[: house.storey_floor[0]] = True
    for s in range(house.num_storeys):
        top = house.storey_floor[s + 1] if s + 1 < house.num_storeys else house.shape[1]
        layers[house.storey_ceiling[s] : top] = True
    return layers


def split_slabs(house: House) -> dict[str, np.ndarray]:
    """The house's voxel grid without slab voxels, and its slabs as top/bottom 2D maps."""
    layers = _slab_layers(house)
    stairs = CATEGORY_ID["stairs"]
    is_stairs = house.instance_category[house.instance] == stairs
    in_slab = layers[None, :, None] & ~is_stairs & (house.material > 0)
    material = np.where(in_slab, 0, house.material).astype(np.uint16)
    instance = np.where(in_slab, 0, house.instance).astype(np.int32)
    num_slabs = house.num_storeys + 1
    X, _, Z = house.shape
    top_mat = np.zeros((num_slabs, X, Z), np.uint16)
    top_inst = np.zeros((num_slabs, X, Z), np.int32)
    bot_mat = np.zeros((num_slabs, X, Z), np.uint16)
    bot_inst = np.zeros((num_slabs, X, Z), np.int32)
    for s in range(num_slabs):
        if s < house.num_storeys:  # slab under storey s: seen from above at its top layer
            y = house.storey_floor[s] - 1
            keep = ~is_stairs[:, y, :]
            top_mat[s] = np.where(keep, house.material[:, y, :], 0)
            top_inst[s] = np.where(keep, house.instance[:, y, :], 0)
        if s > 0:  # slab over storey s-1: seen from below at its lowest layer
            y = house.storey_ceiling[s - 1]
            keep = ~is_stairs[:, y, :]
            bot_mat[s] = np.where(keep, house.material[:, y, :], 0)
            bot_inst[s] = np.where(keep, house.instance[:, y, :], 0)
    return {
        "material": material,
        "instance": instance,
        "top_material": top_mat,
        "top_instance": top_inst,
        "bottom_material": bot_mat,
        "bottom_instance": bot_inst,
    }


def chessboard_distance(solid: np.ndarray) -> np.ndarray:
    """uint8 chessboard distance (voxels) from each voxel to the nearest solid one (at most
    255)."""
    if not solid.any():
        return np.full(solid.shape, 255, np.uint8)
    dist = ndimage.distance_transform_cdt(~solid, metric="chessboard")
    return np.minimum(dist, 255).astype(np.uint8)


def column_runs(solid: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vertical solid runs of every (x, z) column: (offsets[X*Z+1], lo[R], hi[R])."""
    X, Y, Z = solid.shape
    col = np.transpose(solid, (0, 2, 1)).reshape(X * Z, Y)
    pad = np.zeros((X * Z, Y + 2), bool)
    pad[:, 1:-1] = col
    edge = np.diff(pad.astype(np.int8), axis=1)  # +1 where a run starts, -1 one past its end
    cs, ys = np.nonzero(edge == 1)
    _, ye = np.nonzero(edge == -1)
    counts = np.bincount(cs, minlength=X * Z)
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    return offsets, ys.astype(np.int32), ye.astype(np.int32)


def bare_column_distance(house: House, offsets, lo, hi) -> np.ndarray:
    """uint8[X*Z + 1]: chessboard distance of each column to the nearest non-bare one."""
    X, Y, Z = house.shape
    bounds = [0]
    for s in range(house.num_storeys):
        bounds += [int(house.storey_floor[s]), int(house.storey_ceiling[s])]
    bounds.append(Y)
    std_lo, std_hi = np.array(bounds[0::2]), np.array(bounds[1::2])
    counts = np.diff(offsets)
    bare = counts == len(std_lo)
    idx = np.flatnonzero(bare)
    if len(idx):
        first = offsets[idx][:, None] + np.arange(len(std_lo))[None]
        bare[idx] = np.all((lo[first] == std_lo) & (hi[first] == std_hi), axis=1)
    dist = chessboard_distance(~bare.reshape(X, Z))
    return np.concatenate([dist.ravel(), [0]]).astype(np.uint8)


def build_world_bank(houses: list[House]) -> WorldBank:
    """Pack houses for the renderer (about 20 ms per small house, done once per bank)."""
    if not houses:
        raise ValueError("a world bank needs at least one house")
    keys = ("mat", "inst", "dist", "tm", "ti", "bm", "bi", "fm", "fi", "ro", "rl", "rh", "sk")
    parts: dict[str, list[np.ndarray]] = {k: [] for k in keys}
    dims, voxel_off, slab_off, pal_off, run_base = [], [], [], [], []
    nr = nb = 0
    floors = -np.ones((len(houses), MAX_STOREYS), np.int64)
    ceilings = -np.ones((len(houses), MAX_STOREYS), np.int64)
    nv = ns = npal = 0
    for k, house in enumerate(houses):
        if house.num_storeys > MAX_STOREYS:
            raise ValueError(f"house {house.name}: more than {MAX_STOREYS} storeys")
        split = split_slabs(house)
        dims.append(house.shape)
        voxel_off.append(nv)
        slab_off.append(ns)
        pal_off.append(npal)
        parts["mat"].append(split["material"].ravel())
        parts["inst"].append(split["instance"].ravel())
        parts["dist"].append(chessboard_distance(split["material"] > 0).ravel())
        parts["tm"].append(split["top_material"].ravel())
        parts["ti"].append(split["top_instance"].ravel())
        parts["bm"].append(split["bottom_material"].ravel())
        parts["bi"].append(split["bottom_instance"].ravel())
        parts["fm"].append(house.material.ravel().astype(np.uint16))
        parts["fi"].append(house.instance.ravel().astype(np.int32))
        offsets, lo, hi = column_runs(house.material > 0)
        run_base.append(nb)
        parts["ro"].append(offsets + nr)
        parts["rl"].append(lo)
        parts["rh"].append(hi)
        parts["sk"].append(bare_column_distance(house, offsets, lo, hi))
        nr += len(lo)
        nb += len(offsets)
        floors[k, : house.num_storeys] = house.storey_floor
        ceilings[k, : house.num_storeys] = house.storey_ceiling
        nv += house.material.size
        ns += split["top_material"].size
        npal += len(house.palette)
    return WorldBank(
        dims=np.asarray(dims, np.int64),
        voxel_offset=np.asarray(voxel_off, np.int64),
        material=np.concatenate(parts["mat"]),
        instance=np.concatenate(parts["inst"]),
        distance=np.concatenate(parts["dist"]),
        slab_offset=np.asarray(slab_off, np.int64),
        slab_top_material=np.concatenate(parts["tm"]),
        slab_top_instance=np.concatenate(parts["ti"]),
        slab_bottom_material=np.concatenate(parts["bm"]),
        slab_bottom_instance=np.concatenate(parts["bi"]),
        storey_floor=floors,
        storey_ceiling=ceilings,
        num_storeys=np.asarray([h.num_storeys for h in houses], np.int64),
        origin=np.asarray([h.origin for h in houses], np.float64),
        voxel_size=np.asarray([h.voxel_size for h in houses], np.float64),
        full_material=np.concatenate(parts["fm"]),
        full_instance=np.concatenate(parts["fi"]),
        run_base=np.asarray(run_base, np.int64),
        run_offset=np.concatenate(parts["ro"]),
        column_skip=np.concatenate(parts["sk"]),
        run_lo=np.concatenate(parts["rl"]),
        run_hi=np.concatenate(parts["rh"]),
        palette_offset=np.asarray(pal_off, np.int64),
        palette=np.clip(np.concatenate([h.palette for h in houses]), 0.0, 1.0).astype(np.float32),
        texture=np.concatenate([h.texture for h in houses]).astype(np.int8),
        texture_frequency=1.0
        / np.maximum(np.concatenate([h.texture_scale for h in houses]), 1e-3).astype(np.float32),
    )
