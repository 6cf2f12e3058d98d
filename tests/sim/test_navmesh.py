"""Navigation grid, motion (collisions without sliding) and geodesic distances."""

import math

import numpy as np
import pytest

from pirlnav.sim.agent import (
    LOOK_DOWN,
    LOOK_UP,
    MOVE_FORWARD,
    TURN_LEFT,
    TURN_RIGHT,
    build_nav_bank,
    geodesic_distance,
    step_agents,
)


def walk(nav, actions, pos=(0.0, 0.0, 0.0), yaw=0.0):
    bank = build_nav_bank([nav])
    p, y, t = np.array([pos], float), np.array([yaw]), np.zeros(1)
    log = []
    for a in actions:
        collided, moved = step_agents(bank, np.array([a]), np.zeros(1, np.int64), p, y, t)
        log.append((p[0].copy(), y[0], t[0], bool(collided[0]), moved[0]))
    return log


def test_body_clearance_from_walls(room, room_nav):
    # Walls at x = +-3: the body (radius 0.18) keeps its centre at least 0.18 m away.
    pos = room_nav.node_positions(np.flatnonzero(room_nav.navigable.ravel()))
    assert pos[:, 0].max() <= 3.0 - 0.18 and pos[:, 0].min() >= -3.0 + 0.18
    assert pos[:, 2].max() <= 4.0 - 0.18
    # ... and stays off the bed (x in [-1, 1], z in [-4, -2]).
    on_bed = (np.abs(pos[:, 0]) < 1.0) & (pos[:, 2] < -2.0)
    assert not on_bed.any()


def test_forward_turns_and_tilt(room_nav):
    log = walk(
        room_nav,
        [
            MOVE_FORWARD,
            TURN_LEFT,
            TURN_LEFT,
            TURN_LEFT,
            MOVE_FORWARD,
            TURN_RIGHT,
            LOOK_UP,
            LOOK_DOWN,
            LOOK_DOWN,
        ],
    )
    assert np.allclose(log[0][0], [0.0, 0.0, -0.25])  # yaw 0 faces -z
    assert log[3][1] == pytest.approx(math.pi / 2)  # three left turns: +90 deg
    assert np.allclose(log[4][0], [-0.25, 0.0, -0.25])  # facing -x now
    assert log[5][1] == pytest.approx(math.pi / 3)
    assert [entry[2] for entry in log[6:]] == pytest.approx([math.pi / 6, 0.0, -math.pi / 6])


def test_collision_stops_without_sliding(room_nav):
    # Walk at yaw 30 deg (towards -x, -z) until the far wall blocks the way:
    # every blocked step keeps the agent on its line of travel.
    yaw = math.radians(30)
    assert room_nav.nodes_at(np.array([[1.5, 0.0, 3.0]]))[0] >= 0
    log = walk(room_nav, [MOVE_FORWARD] * 40, pos=(1.5, 0.0, 3.0), yaw=yaw)
    direction = np.array([-math.sin(yaw), -math.cos(yaw)])
    start = np.array([1.5, 3.0])
    for p, *_ in log:
        off = p[[0, 2]] - start
        assert abs(off[0] * direction[1] - off[1] * direction[0]) < 1e-9  # no sideways motion
    assert any(c for *_, c, _ in log)
    moved = [m for *_, m in log]
    assert all(m <= 0.25 + 1e-9 for m in moved)
    last = log[-1][0]
    assert room_nav.nodes_at(last[None])[0] >= 0  # still on the navigable area


def test_geodesic_around_obstacle(room, room_nav):
    bank = build_nav_bank([room_nav])
    # From in front of the bed's foot to behind... the bed is against the wall, so go round a
    # wall-free path: straight-line distance must be matched within the 16-neighbour error.
    a = np.array([[-2.0, 0.0, 3.0]])
    b = np.array([[2.0, 0.0, -3.0]])
    field = room_nav.distances_from(room_nav.nodes_at(b))
    d = geodesic_distance(bank, np.zeros(1, np.int64), a, field, np.zeros(1))[0]
    straight = np.linalg.norm((a - b)[0, [0, 2]])
    assert straight <= d <= straight * 1.03 + 0.15


def test_islands_removed(room, room_nav):
    # The bed's top has headroom for the body but cannot be reached: not navigable.
    assert room_nav.nodes_at(np.array([[0.0, 0.5, -3.0]]))[0] == -1
