"""World bank packing, and both renderers agreeing in generated one- and two-storey houses."""

import numpy as np
import pytest

from pirlnav.sim.generate import generate_house
from pirlnav.sim.navmesh import build_navgrid
from pirlnav.sim.render import Renderer
from pirlnav.sim.world import build_world_bank, column_runs


def test_column_runs():
    solid = np.zeros((2, 6, 1), bool)
    solid[0, [0, 1, 4], 0] = True
    solid[1, :, 0] = True
    offsets, lo, hi = column_runs(solid)
    assert offsets.tolist() == [0, 2, 3]
    assert list(zip(lo, hi)) == [(0, 2), (4, 5), (0, 6)]


def views(house, n, rng):
    nav = build_navgrid(house)
    nodes = rng.choice(np.flatnonzero(nav.navigable.ravel()), n)
    return nav.node_positions(nodes) + np.array([0.0, 0.88, 0.0]), rng.uniform(-np.pi, np.pi, n)


@pytest.mark.parametrize("preset,seed", [("S", 0), ("M", 0), ("M", 4)])
def test_kernels_agree_in_generated_houses(preset, seed):
    house = generate_house(preset, seed)
    bank = build_world_bank([house])
    rng = np.random.default_rng(seed)
    cam, yaw = views(house, 24, rng)
    r = Renderer(bank, 40, 40)
    zeros = np.zeros(len(cam), np.int64)
    a = {
        k: v.copy()
        for k, v in r.render(zeros, cam, yaw, np.zeros(len(cam)), method="pixel").items()
    }
    b = r.render(zeros, cam, yaw, np.zeros(len(cam)), method="columns")
    close = np.abs(a["depth"] - b["depth"]) < 1e-3
    assert close.mean() > 0.9999  # both exact: only float ties at voxel edges may differ
    assert (a["instance"] == b["instance"]).mean() > 0.9999
    assert np.all(b["depth"] > 0) and np.all(a["depth"] > 0)


def test_bank_of_several_houses_renders_each():
    houses = [generate_house("S", s) for s in range(3)]
    bank = build_world_bank(houses)
    rng = np.random.default_rng(1)
    cams, yaws, idx = [], [], []
    for k, h in enumerate(houses):
        c, y = views(h, 4, rng)
        cams.append(c)
        yaws.append(y)
        idx += [k] * 4
    r = Renderer(bank, 24, 24)
    out = r.render(np.array(idx), np.concatenate(cams), np.concatenate(yaws), np.zeros(12))
    for j, k in enumerate(idx):  # every pixel hits geometry of its own house
        single = Renderer(build_world_bank([houses[k]]), 24, 24).render(
            np.zeros(1, np.int64),
            np.concatenate(cams)[j : j + 1],
            np.concatenate(yaws)[j : j + 1],
            np.zeros(1),
        )
        assert np.array_equal(single["instance"][0], out["instance"][j])
        assert np.array_equal(single["rgb"][0], out["rgb"][j])
