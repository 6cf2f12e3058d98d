"""export-scene: the .glb loads back with trimesh, its bounds are the house's, every instance is
there once with its category, and rays against the mesh stop where the voxel world's do."""

import json

import numpy as np
import pytest
import trimesh

from pirlnav.cli import main
from pirlnav.sim.categories import CATEGORIES
from pirlnav.sim.export import SEMANTIC_TITLE, export_scene, semantic_color
from pirlnav.sim.generate import generate_house
from pirlnav.sim.navmesh import build_navgrid
from pirlnav.sim.render import cast_rays
from pirlnav.sim.world import build_world_bank


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    house = generate_house("S", 1_000_000)
    out = tmp_path_factory.mktemp("scene")
    return house, export_scene(house, out)


def present(house):
    """Instance ids that own at least one voxel."""
    ids = np.unique(house.instance)
    return [int(i) for i in ids if i > 0]


def test_glb_loads_with_the_house_bounds_and_one_mesh_per_instance(exported):
    house, paths = exported
    scene = trimesh.load(paths["glb"])
    solid = np.argwhere(house.instance > 0)
    lo = house.origin + solid.min(0) * house.voxel_size
    hi = house.origin + (solid.max(0) + 1) * house.voxel_size
    assert np.allclose(scene.bounds, [lo, hi], atol=1e-5)
    names = sorted(scene.geometry)
    want = sorted(f"{i}_{CATEGORIES[house.instance_category[i]]}" for i in present(house))
    assert names == want
    for name, mesh in scene.geometry.items():
        i = int(name.split("_")[0])
        assert np.allclose(mesh.bounds.ravel(), house.instance_bbox[i], atol=1e-4), name
        colours = np.unique(mesh.visual.vertex_colors[:, :3], axis=0)
        pal = np.unique(
            np.round(house.palette[np.unique(house.material[house.instance == i])] * 255), axis=0
        )
        # every face wears one of the instance's materials (a material wholly inside shows none)
        assert (np.abs(colours[:, None] - pal[None]).max(-1) <= 1).any(1).all(), name


def test_semantic_txt_lists_every_instance_once_with_category_and_room(exported):
    house, paths = exported
    lines = paths["semantic_txt"].read_text().splitlines()
    assert lines[0] == SEMANTIC_TITLE
    rows = [line.split(",") for line in lines[1:]]
    ids = [int(r[0]) for r in rows]
    assert ids == list(range(1, len(house.instance_category)))
    for r in rows:
        i = int(r[0])
        assert r[2] == f'"{CATEGORIES[house.instance_category[i]]}"'
        assert int(r[3]) == house.instance_room[i]
        assert r[1] == "".join(f"{v:02X}" for v in semantic_color(i))
    assert len({r[1] for r in rows}) == len(rows)  # colours tell instances apart
    sem = trimesh.load(paths["semantic_glb"])
    for name, mesh in sem.geometry.items():
        i = int(name.split("_")[0])
        assert (mesh.visual.vertex_colors[:, :3] == semantic_color(i)).all(), name


def test_configs_name_the_files(exported):
    house, paths = exported
    stage = json.loads(paths["stage"].read_text())
    assert stage["render_asset"] == f"{house.name}.glb"
    assert stage["semantic_asset"] == f"{house.name}.semantic.glb"
    assert stage["semantic_descriptor_filename"] == f"{house.name}.semantic.txt"
    assert stage["up"] == [0.0, 1.0, 0.0] and stage["front"] == [0.0, 0.0, -1.0]
    dataset = json.loads(paths["dataset"].read_text())
    assert dataset["stages"]["paths"][".json"] == [paths["stage"].name]


def ray_mesh(vertices, origins, dirs):
    """First hit distance of each ray on a triangle soup (Moeller-Trumbore), inf for none."""
    v0, v1, v2 = vertices[:, 0], vertices[:, 1], vertices[:, 2]
    e1, e2 = v1 - v0, v2 - v0
    out = np.full(len(origins), np.inf)
    for k, (o, d) in enumerate(zip(origins, dirs)):
        p = np.cross(d, e2)
        det = np.einsum("ij,ij->i", e1, p)
        ok = np.abs(det) > 1e-12
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        s = o - v0
        u = np.einsum("ij,ij->i", s, p) * inv
        q = np.cross(s, e1)
        v = (q @ d) * inv
        t = np.einsum("ij,ij->i", e2, q) * inv
        hit = ok & (u >= -1e-9) & (v >= -1e-9) & (u + v <= 1 + 1e-9) & (t > 1e-9)
        if hit.any():
            out[k] = t[hit].min()
    return out


def test_rays_on_the_mesh_agree_with_the_voxel_world(exported):
    house, paths = exported
    scene = trimesh.load(paths["glb"])
    tris = np.concatenate([m.triangles for m in scene.geometry.values()]).astype(np.float64)
    nav = build_navgrid(house)
    nodes = np.flatnonzero(nav.navigable.ravel())
    rng = np.random.default_rng(0)
    origins = nav.node_positions(rng.choice(nodes, 12, replace=False)) + [0.0, 0.88, 0.0]
    yaw = rng.uniform(-np.pi, np.pi, 12)
    pitch = rng.uniform(-0.6, 0.6, 12)
    dirs = np.stack([-np.sin(yaw) * np.cos(pitch), np.sin(pitch), -np.cos(yaw) * np.cos(pitch)], 1)
    t_voxel, inst = cast_rays(build_world_bank([house]), 0, origins, dirs)
    t_mesh = ray_mesh(tris, origins, dirs)
    assert (inst > 0).all()
    assert np.allclose(t_mesh, t_voxel, atol=1e-4), np.c_[t_mesh, t_voxel]


def test_cli_export_scene_and_glb_scene_ids(tmp_path, capsys):
    main(
        [
            "export-scene",
            "S-1",
            "--out",
            str(tmp_path / "scenes" / "embedded" / "v2"),
            "--data-dir",
            str(tmp_path),
        ]
    )
    assert (tmp_path / "houses" / "v2" / "S-000001.npz").is_file()  # generated when missing
    assert (tmp_path / "scenes" / "embedded" / "v2" / "S-000001.glb").is_file()
    main(
        [
            "export-scene",
            "S-1",
            "--benchmark",
            "v1",
            "--out",
            str(tmp_path / "v1"),
            "--data-dir",
            str(tmp_path),
        ]
    )
    assert (tmp_path / "houses" / "v1" / "S-000001.npz").is_file()  # v1's generator
    assert "S-000001:" in capsys.readouterr().out
    main(
        [
            "episodes",
            "--houses",
            "2",
            "--start",
            "1",
            "--per-house",
            "2",
            "--scene-format",
            "glb",
            "--data-dir",
            str(tmp_path),
            "--out",
            str(tmp_path / "ep"),
        ]
    )
    from pirlnav.task.dataset import read_dataset
    from pirlnav.task.env import load_houses

    ds = read_dataset(tmp_path / "ep")
    assert {e.scene_id for e in ds.episodes} == {
        "embedded/v2/S-1000001.glb",
        "embedded/v2/S-1000002.glb",
    }
    assert sorted(p.name for p in (tmp_path / "ep" / "content").iterdir()) == [
        "S-1000001.json.gz",
        "S-1000002.json.gz",
    ]
    assert all(ds.goals_of(e) for e in ds.episodes)
    assert [h.name for h in load_houses(ds, tmp_path / "houses")] == ["S-1000001", "S-1000002"]
    with pytest.raises(SystemExit) as exc:
        main(["export-scene", "nohouse", "--out", str(tmp_path / "x")])
    assert exc.value.code == 2 and "nohouse" in capsys.readouterr().err


def test_glb_is_gltf2_binary_with_vertex_colours_and_named_nodes(exported):
    """What habitat-sim's glTF importer reads: a glTF 2.0 binary, one node per instance, each
    primitive with positions and COLOR_0 (no textures)."""
    import struct

    house, paths = exported
    data = paths["glb"].read_bytes()
    magic, version, length = struct.unpack("<4sII", data[:12])
    assert (magic, version, length) == (b"glTF", 2, len(data))
    size, kind = struct.unpack("<I4s", data[12:20])
    gltf = json.loads(data[20 : 20 + size])
    assert kind == b"JSON" and gltf["asset"]["version"] == "2.0"
    names = [n["name"] for n in gltf["nodes"]]
    assert len(names) == len(present(house)) == len(set(names))
    for mesh in gltf["meshes"]:
        for prim in mesh["primitives"]:
            assert {"POSITION", "COLOR_0"} <= set(prim["attributes"])
    assert "images" not in gltf and "textures" not in gltf
