"""The House: a generated voxel world plus the tables that give its voxels meaning.

Frame: Habitat's, y up, metres. Voxel (i, j, k) covers
`origin + voxel_size * ([i, j, k], [i + 1, j + 1, k + 1])` along (x, y, z). Storey `s` walks on
the top of its floor slab, voxel layer `storey_floor[s]` being the first empty layer above it.
Houses are written as one `.npz` per (preset, seed) so a cache is a folder of them.
"""

from __future__ import annotations

import os
import zipfile
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from pirlnav.atomic import atomic_path

GENERATOR_VERSIONS = (1, 2)
"""House generator versions that can be made: 1 is benchmark v1's, 2 benchmark v2's (stairs of
0.1 m risers, docs/benchmark.md). A version never changes once released: a change to how houses
are made is a new version, so every file made with an old one can be made again bit for bit."""
GENERATOR_VERSION = 2
"""The version new houses are made with (benchmark v2's)."""


class HouseFileError(ValueError):
    """A house file is missing, unreadable or inconsistent."""


@dataclass(frozen=True, eq=False)
class House:
    """A procedurally generated house (see the module docstring for the frame)."""

    seed: int
    """Generation seed; with `preset` and `version` it fixes every voxel."""
    preset: str
    """Size preset it was generated with (`S`, `M`, ...)."""
    voxel_size: float
    """Edge of one voxel in metres."""
    origin: np.ndarray
    """float64[3]: world position of the min corner of voxel (0, 0, 0)."""
    material: np.ndarray
    """uint16[X, Y, Z]: palette index of each voxel, 0 = empty (slabs included)."""
    instance: np.ndarray
    """int32[X, Y, Z]: instance id of each voxel, 0 = empty."""
    storey_floor: np.ndarray
    """int32[F]: voxel y index of the first empty layer above storey f's floor slab."""
    storey_ceiling: np.ndarray
    """int32[F]: voxel y index of the lowest layer of the slab above storey f."""
    palette: np.ndarray
    """float32[M, 3]: RGB in [0, 1] of each material; row 0 unused."""
    texture: np.ndarray
    """int8[M]: texture kind of each material (sim.categories.TEXTURE_*)."""
    texture_scale: np.ndarray
    """float32[M]: spatial period of each material's texture in metres."""
    instance_category: np.ndarray
    """int32[I]: category id (sim.categories.CATEGORIES) of each instance; row 0 unused (-1)."""
    instance_room: np.ndarray
    """int32[I]: room index of each instance, -1 for house-wide structure."""
    instance_bbox: np.ndarray
    """float32[I, 6]: world-space [xmin, ymin, zmin, xmax, ymax, zmax] of each instance."""
    room_type: np.ndarray
    """int32[R]: room type id (sim.categories.ROOM_TYPES) of each room."""
    room_storey: np.ndarray
    """int32[R]: storey index of each room."""
    room_rect: np.ndarray
    """float32[R, 4]: world-space floor rectangle [xmin, zmin, xmax, zmax] of each room."""
    version: int = 1
    """House generator version that made it (GENERATOR_VERSIONS)."""

    @property
    def name(self) -> str:
        """Scene name used in episode files (Habitat's `scene_id` basename)."""
        return f"{self.preset}-{self.seed:06d}"

    @property
    def shape(self) -> tuple[int, int, int]:
        """Voxel grid shape (X, Y, Z)."""
        return tuple(self.material.shape)  # type: ignore[return-value]

    @property
    def num_storeys(self) -> int:
        """Number of floors."""
        return int(len(self.storey_floor))

    def floor_height(self, storey: int) -> float:
        """World y of the walking surface of a storey."""
        return float(self.origin[1] + self.storey_floor[storey] * self.voxel_size)

    def storey_at(self, y: float) -> int:
        """Storey whose walking plane is the highest at or below height y (within 5 cm)."""
        return int(self.storeys_at(np.array([y]))[0])

    def storeys_at(self, y: np.ndarray) -> np.ndarray:
        """`storey_at` of every height in y (N,): the highest storey whose walking plane is at
        or below it (within 5 cm), 0 below them all."""
        floors = np.array([self.floor_height(s) for s in range(self.num_storeys)])
        below = floors[None] <= np.asarray(y, np.float64)[:, None] + 0.05
        return np.maximum(np.where(below, np.arange(len(floors)), -1).max(axis=1), 0)

    def world_to_voxel(self, points: np.ndarray) -> np.ndarray:
        """Integer voxel indices (..., 3) of world points (..., 3)."""
        return np.floor((np.asarray(points) - self.origin) / self.voxel_size).astype(np.int64)

    def voxel_center(self, index: np.ndarray) -> np.ndarray:
        """World position (..., 3) of voxel centres (..., 3)."""
        return self.origin + (np.asarray(index, dtype=np.float64) + 0.5) * self.voxel_size


def check_generator_version(version: int) -> int:
    """`version` when it is one of GENERATOR_VERSIONS, else a ValueError naming them."""
    if version not in GENERATOR_VERSIONS:
        known = ", ".join(str(v) for v in GENERATOR_VERSIONS)
        raise ValueError(f"unknown house generator version {version!r}; known: {known}")
    return int(version)


def _array_fields() -> list[str]:
    """The House fields stored as arrays of the same name (the version is stored apart)."""
    return [f.name for f in fields(House) if f.name != "version"]


def house_path(
    cache_dir: str | os.PathLike, preset: str, seed: int, version: int = GENERATOR_VERSION
) -> Path:
    """Where a house lives in a cache folder: one subfolder per generator version."""
    return Path(cache_dir) / f"v{version}" / f"{preset}-{seed:06d}.npz"


def save_house(house: House, path: str | os.PathLike) -> None:
    """Write a house atomically (temporary file in the same folder, then rename)."""
    arrays = {name: np.asarray(getattr(house, name)) for name in _array_fields()}
    arrays["generator_version"] = np.asarray(house.version)
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.savez_compressed(fh, **arrays)


def load_house(path: str | os.PathLike) -> House:
    """Read a house file; HouseFileError names the file and what is wrong."""
    path = Path(path)
    if not path.is_file():
        raise HouseFileError(f"{path}: no such house file")
    try:
        with np.load(path, allow_pickle=False) as data:
            values = {name: data[name] for name in _array_fields()}
            version = int(data["generator_version"])
    except (OSError, KeyError, ValueError, zipfile.BadZipFile, EOFError) as err:
        raise HouseFileError(f"{path}: not a readable house file ({err})") from None
    if version not in GENERATOR_VERSIONS:
        raise HouseFileError(
            f"{path}: generator version {version}, expected one of "
            f"{', '.join(str(v) for v in GENERATOR_VERSIONS)}"
        )
    values["version"] = version
    values["seed"] = int(values["seed"])
    values["preset"] = str(values["preset"])
    values["voxel_size"] = float(values["voxel_size"])
    house = House(**values)
    if house.material.shape != house.instance.shape or house.material.ndim != 3:
        raise HouseFileError(f"{path}: material and instance grids disagree in shape")
    return house
