"""An embedded house as a habitat-sim scene: glTF binary meshes and HM3D-style semantics.

`export_scene` writes, for a house named NAME (e.g. `S-1000000`):
- `NAME.glb`: one mesh per instance (walls, floors, furniture, ...), named
  `<id>_<category>`, in habitat's frame (y up, -z forward, metres: the house's own world
  coordinates), each voxel face coloured with its material (vertex colours, no textures);
- `NAME.semantic.glb`: the same geometry, each instance in its own flat colour;
- `NAME.semantic.txt`: HM3D's annotation list, a title line, then one line per instance,
  `id,HEX,"category",room` (room -1 for house-wide structure such as outer walls);
- `NAME.stage_config.json` and `NAME.scene_dataset_config.json`: a stage naming those three
  files and a scene dataset holding it, for habitat-sim's MetadataMediator.

The meshes are the voxel surfaces: a face wherever a solid voxel meets empty space, so a ray
meets the mesh where the voxel world's ray caster stops (tests/sim/test_export.py).
Written with trimesh; none of it has been loaded by habitat-sim itself (README).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from pirlnav.atomic import write_bytes_atomic
from pirlnav.sim.categories import CATEGORIES
from pirlnav.sim.house import House

SEMANTIC_TITLE = "HM3D Semantic Annotations"


def semantic_color(instance: np.ndarray | int) -> np.ndarray:
    """A distinct 24-bit colour per instance id (an odd multiplier is a bijection mod 2^24)."""
    code = (np.asarray(instance, np.uint64) * np.uint64(2654435761)) % np.uint64(1 << 24)
    return np.stack([(code >> np.uint64(s)) & np.uint64(255) for s in (16, 8, 0)], -1).astype(
        np.uint8
    )


def surface_quads(solid: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exposed voxel faces of a solid grid: (voxel index (F, 3), axis (F,), sign (F,)); a face
    is exposed where the neighbour across it is empty or outside the grid."""
    voxels, axes, signs = [], [], []
    for axis in range(3):
        pad = [(0, 0)] * 3
        pad[axis] = (1, 1)
        p = np.pad(solid, pad)
        inner = [slice(None)] * 3
        for sign in (-1, 1):
            inner[axis] = slice(1 + sign, p.shape[axis] - 1 + sign)
            idx = np.argwhere(solid & ~p[tuple(inner)])
            voxels.append(idx)
            axes.append(np.full(len(idx), axis))
            signs.append(np.full(len(idx), sign))
    return np.concatenate(voxels), np.concatenate(axes), np.concatenate(signs)


def quad_vertices(voxels: np.ndarray, axes: np.ndarray, signs: np.ndarray) -> np.ndarray:
    """Corner voxel coordinates (F, 4, 3) of each face, counter-clockwise seen from outside."""
    corners = np.empty((len(voxels), 4, 3), np.float64)
    base = voxels.astype(np.float64)
    for axis in range(3):
        b, c = (axis + 1) % 3, (axis + 2) % 3  # e_b x e_c = e_axis
        m = axes == axis
        plane = base[m, axis] + (signs[m] > 0)
        square = np.array([(0, 0), (1, 0), (1, 1), (0, 1)], np.float64)
        for k, (db, dc) in enumerate(square):
            corners[m, k, axis] = plane
            corners[m, k, b] = base[m, b] + db
            corners[m, k, c] = base[m, c] + dc
    flip = signs < 0
    corners[flip] = corners[flip][:, ::-1]
    return corners


def house_meshes(house: House, semantic: bool = False) -> dict[str, object]:
    """One trimesh.Trimesh per instance of the house, keyed `<id>_<category>`: its material
    colours, or (semantic) its instance colour."""
    import trimesh

    voxels, axes, signs = surface_quads(house.instance > 0)
    inst = house.instance[tuple(voxels.T)]
    if semantic:
        rgb = semantic_color(inst)
    else:
        rgb = np.clip(np.round(house.palette[house.material[tuple(voxels.T)]] * 255), 0, 255)
    rgba = np.concatenate([rgb.astype(np.uint8), np.full((len(inst), 1), 255, np.uint8)], 1)
    corners = house.origin + quad_vertices(voxels, axes, signs) * house.voxel_size
    meshes = {}
    order = np.argsort(inst, kind="stable")
    bounds = np.searchsorted(inst[order], np.arange(len(house.instance_category) + 1))
    for i in range(1, len(house.instance_category)):
        faces = order[bounds[i] : bounds[i + 1]]
        if not len(faces):
            continue
        n = len(faces)
        tris = np.arange(4 * n).reshape(n, 4)[:, [0, 1, 2, 0, 2, 3]].reshape(-1, 3)
        mesh = trimesh.Trimesh(
            vertices=corners[faces].reshape(-1, 3),
            faces=tris,
            vertex_colors=np.repeat(rgba[faces], 4, axis=0),
            process=False,
        )
        meshes[f"{i}_{CATEGORIES[house.instance_category[i]]}"] = mesh
    return meshes


def semantic_lines(house: House) -> list[str]:
    """HM3D's `.semantic.txt`: the title, then `id,HEX,"category",room` per instance."""
    lines = [SEMANTIC_TITLE]
    for i in range(1, len(house.instance_category)):
        r, g, b = semantic_color(i)
        name = CATEGORIES[house.instance_category[i]]
        lines.append(f'{i},{r:02X}{g:02X}{b:02X},"{name}",{int(house.instance_room[i])}')
    return lines


def _glb(meshes: dict[str, object]) -> bytes:
    import trimesh

    scene = trimesh.Scene()
    for name, mesh in meshes.items():
        scene.add_geometry(mesh, geom_name=name, node_name=name)
    return scene.export(file_type="glb")


def export_scene(house: House, out: str | os.PathLike) -> dict[str, Path]:
    """Write the house's scene files into `out` (see the module docstring); their paths."""
    out = Path(out)
    name = house.name
    paths = {
        "glb": out / f"{name}.glb",
        "semantic_glb": out / f"{name}.semantic.glb",
        "semantic_txt": out / f"{name}.semantic.txt",
        "stage": out / f"{name}.stage_config.json",
        "dataset": out / f"{name}.scene_dataset_config.json",
    }
    stage = {
        "render_asset": paths["glb"].name,
        "semantic_asset": paths["semantic_glb"].name,
        "semantic_descriptor_filename": paths["semantic_txt"].name,
        "up": [0.0, 1.0, 0.0],
        "front": [0.0, 0.0, -1.0],
        "semantic_up": [0.0, 1.0, 0.0],
        "semantic_front": [0.0, 0.0, -1.0],
        "units_to_meters": 1.0,
        "requires_lighting": False,
        "has_semantic_textures": False,
    }
    dataset = {"stages": {"paths": {".json": [paths["stage"].name]}}}
    write_bytes_atomic(paths["glb"], _glb(house_meshes(house)))
    write_bytes_atomic(paths["semantic_glb"], _glb(house_meshes(house, semantic=True)))
    write_bytes_atomic(paths["semantic_txt"], ("\n".join(semantic_lines(house)) + "\n").encode())
    write_bytes_atomic(paths["stage"], json.dumps(stage, indent=2).encode())
    write_bytes_atomic(paths["dataset"], json.dumps(dataset, indent=2).encode())
    return paths
