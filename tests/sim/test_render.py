"""Renderer: depth against a hand-built scene with known distances; both kernels agree."""

import math

import numpy as np
import pytest

from pirlnav.sim.categories import CATEGORY_ID
from pirlnav.sim.handmade import handmade_house
from pirlnav.sim.render import Renderer, cast_rays, focal_length, normalise_depth
from pirlnav.sim.world import build_world_bank

EYE = 0.88


@pytest.fixture(scope="module")
def box_room():
    # 4 m (x) by 6 m (z) room, walls at x = +-2 and z = +-3; a 1 m cube centred at x = 0,
    # z = -1.5 (its near face at z = -1.0) standing on the floor.
    house = handmade_house(4.0, 6.0, [("cabinet", -0.5, 0.0, -2.0, 0.5, 1.0, -1.0)])
    return house, build_world_bank([house])


def render_one(bank, pos, yaw, pitch=0.0, res=33, method="auto"):
    r = Renderer(bank, res, res)
    return r.render(
        np.zeros(1, np.int64), np.array([pos]), np.array([yaw]), np.array([pitch]), method=method
    )


@pytest.mark.parametrize("method", ["pixel", "columns"])
def test_depth_matches_known_distances(box_room, method):
    house, bank = box_room
    out = render_one(bank, [0.0, EYE, 0.0], 0.0, method=method)
    c = 16  # centre pixel of a 33x33 image looks straight ahead
    assert out["depth"][0, c, c] == pytest.approx(1.0, abs=1e-4)  # cube face at z = -1
    assert house.instance_category[out["instance"][0, c, c]] == CATEGORY_ID["cabinet"]
    # Facing +x (yaw -90 deg) the wall at x = 2 is 2 m away; facing -z past the cube, 3 m.
    out = render_one(bank, [0.0, EYE, 0.0], -math.pi / 2, method=method)
    assert out["depth"][0, c, c] == pytest.approx(2.0, abs=1e-4)
    assert house.instance_category[out["instance"][0, c, c]] == CATEGORY_ID["wall"]
    out = render_one(bank, [1.5, EYE, 0.0], 0.0, method=method)
    assert out["depth"][0, c, c] == pytest.approx(3.0, abs=1e-4)


@pytest.mark.parametrize("method", ["pixel", "columns"])
def test_depth_is_z_depth_off_axis(box_room, method):
    # Facing the +x wall 2 m away, every pixel on it has z-depth 2 (not Euclidean distance).
    _, bank = box_room
    out = render_one(bank, [0.0, EYE, 0.0], -math.pi / 2, method=method)
    assert np.allclose(out["depth"][0, 10:23, 3:30], 2.0, atol=1e-4)


def test_floor_pixel_distance_and_pitch(box_room):
    _, bank = box_room
    res = 33
    # Looking down 30 deg, the centre ray meets the floor at 0.88 / sin(30) along the ray,
    # z-depth equal to that distance (it is the camera axis).
    out = render_one(bank, [0.0, EYE, 1.0], math.pi, pitch=-math.radians(30), res=res)
    assert out["depth"][0, 16, 16] == pytest.approx(EYE / math.sin(math.radians(30)), abs=1e-3)
    # In a level view, a floor pixel's z-depth is eye height * focal / rows below centre.
    out = render_one(bank, [0.0, EYE, 1.0], math.pi, res=res)
    f = focal_length(res)
    r = 30
    v = (res / 2 - r - 0.5) / f
    assert out["depth"][0, r, 16] == pytest.approx(EYE / -v, rel=1e-3)


def test_level_kernels_agree_on_random_views(box_room):
    _, bank = box_room
    g = np.random.default_rng(0)
    n = 16
    pos = np.c_[g.uniform(-1.5, 1.5, n), np.full(n, EYE), g.uniform(0.0, 2.5, n)]
    yaw = g.uniform(-math.pi, math.pi, n)
    r = Renderer(bank, 48, 64)
    a = {
        k: v.copy()
        for k, v in r.render(np.zeros(n, np.int64), pos, yaw, np.zeros(n), method="pixel").items()
    }
    b = r.render(np.zeros(n, np.int64), pos, yaw, np.zeros(n), method="columns")
    assert np.abs(a["depth"] - b["depth"]).max() < 1e-3
    assert (a["instance"] != b["instance"]).mean() < 1e-3
    assert np.abs(a["rgb"].astype(int) - b["rgb"]).max() <= 2 or (
        (np.abs(a["rgb"].astype(int) - b["rgb"]) > 2).mean() < 1e-3
    )


def test_pitch_up_sees_ceiling(box_room):
    house, bank = box_room
    out = render_one(bank, [0.0, EYE, 1.0], 0.0, pitch=math.radians(90))
    assert house.instance_category[out["instance"][0, 16, 16]] == CATEGORY_ID["ceiling"]
    assert out["depth"][0, 16, 16] == pytest.approx(2.4 - EYE, abs=1e-3)


def test_normalised_depth_is_habitats():
    d = np.array([0.1, 0.5, 2.75, 5.0, 9.0])
    assert np.allclose(normalise_depth(d), [0.0, 0.0, 0.5, 1.0, 1.0])


def test_cast_rays_hits_cube(box_room):
    house, bank = box_room
    t, inst = cast_rays(bank, 0, np.array([[0.0, 0.5, 0.0]]), np.array([[0.0, 0.0, -1.0]]))
    assert t[0] == pytest.approx(1.0, abs=1e-4)
    assert house.instance_category[inst[0]] == CATEGORY_ID["cabinet"]


def test_bad_resolution(box_room):
    _, bank = box_room
    with pytest.raises(ValueError, match="resolution"):
        Renderer(bank, 0, 64)
