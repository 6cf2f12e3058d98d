"""Hand-checked success, SPL and soft SPL (REFERENCE.md formulas)."""

import numpy as np
import pytest

from pirlnav.task.metrics import soft_spl, spl, success


def test_success_needs_stop_and_distance():
    stop = np.array([True, True, False, True])
    dist = np.array([0.05, 0.1, 0.0, 0.3])
    assert success(stop, dist).tolist() == [1.0, 0.0, 0.0, 0.0]  # strictly below 0.1 m


def test_spl_cases():
    # d0 = 4: walked 4 (optimal) -> 1; walked 8 -> 0.5; walked 3 (shorter than d0) -> 1;
    # failure -> 0 whatever the path.
    s = spl(np.array([1.0, 1.0, 1.0, 0.0]), np.full(4, 4.0), np.array([4.0, 8.0, 3.0, 4.0]))
    assert s.tolist() == pytest.approx([1.0, 0.5, 1.0, 0.0])


def test_soft_spl_cases():
    # d0 = 5, ended 1 m away after walking 10 m: (1 - 1/5) * 5/10 = 0.4.
    assert soft_spl(np.array([1.0]), np.array([5.0]), np.array([10.0]))[0] == pytest.approx(0.4)
    # Ended farther than it started: progress clipped at 0.
    assert soft_spl(np.array([7.0]), np.array([5.0]), np.array([3.0]))[0] == 0.0
    # At the goal after the optimal path: 1.
    assert soft_spl(np.array([0.0]), np.array([5.0]), np.array([5.0]))[0] == pytest.approx(1.0)
