"""Habitat's ObjectNav measures as array functions (REFERENCE.md: success, SPL, soft SPL)."""

from __future__ import annotations

import numpy as np


def success(called_stop: np.ndarray, distance: np.ndarray, success_distance: float = 0.1):
    """1.0 where STOP was called within `success_distance` (m) geodesic of a view point."""
    return (np.asarray(called_stop) & (np.asarray(distance) < success_distance)).astype(np.float64)


def _efficiency(d0: np.ndarray, path_length: np.ndarray) -> np.ndarray:
    d0 = np.asarray(d0, np.float64)
    return d0 / np.maximum(np.maximum(d0, np.asarray(path_length, np.float64)), 1e-12)


def spl(succeeded: np.ndarray, d0: np.ndarray, path_length: np.ndarray) -> np.ndarray:
    """Success weighted by path length: S * d0 / max(d0, L)."""
    return np.asarray(succeeded, np.float64) * _efficiency(d0, path_length)


def soft_spl(distance: np.ndarray, d0: np.ndarray, path_length: np.ndarray) -> np.ndarray:
    """max(0, 1 - d / d0) * d0 / max(d0, L), d the final geodesic distance to the goal."""
    d0 = np.asarray(d0, np.float64)
    progress = np.maximum(0.0, 1.0 - np.asarray(distance, np.float64) / np.maximum(d0, 1e-12))
    return progress * _efficiency(d0, path_length)
