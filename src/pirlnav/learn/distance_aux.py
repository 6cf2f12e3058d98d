"""An auxiliary loss for BC: estimate the geodesic distance to the goal from the policy's state.

The paper's section 7 puts 11% of its agent's failures on the last mile and suggests that
"better goal-distance estimators could help". During demo replay the env knows, at every pose,
the geodesic distance to the nearest goal view point (`ObjectNavEnv.distance`); the policy's
distance head (`PolicyConfig.distance_head`) predicts log(1 + d) from the GRU output, and the
smooth L1 loss on that scale (a metre counts more near the goal than far from it), weighted by
`BCConfig.distance_aux`, is added to BC's. The head is part of the policy, so checkpoints carry
it and `pirlnav agreement` reports its error on held-out demos (`DISTANCE_BINS`). Not in the
paper's agent.
"""

from __future__ import annotations

from itertools import pairwise

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

DISTANCE_BINS = (0.0, 1.0, 2.0, 4.0, 8.0, float("inf"))
"""Bins of the true distance (m) in which the head's error is reported."""


def distance_loss(predicted_log: Tensor, distance: Tensor) -> tuple[Tensor, Tensor]:
    """(smooth L1 of the predicted log(1 + d) against the true one, mean absolute error in
    metres) over the steps whose distance is finite; both 0 when none is."""
    finite = torch.isfinite(distance)
    if not bool(finite.any()):
        zero = predicted_log.sum() * 0.0
        return zero, zero.detach()
    pred, d = predicted_log.float()[finite], distance.float()[finite]
    loss = F.smooth_l1_loss(pred, torch.log1p(d))
    return loss, (torch.expm1(pred.detach()) - d).abs().mean()


def distance_errors(predicted_m: np.ndarray, true_m: np.ndarray) -> list[dict]:
    """Per bin of the true distance (DISTANCE_BINS): steps, mean absolute error (m) and the
    median of |error| / true distance."""
    ok = np.isfinite(true_m)
    p, t = np.asarray(predicted_m, np.float64)[ok], np.asarray(true_m, np.float64)[ok]
    out = []
    for lo, hi in pairwise(DISTANCE_BINS):
        m = (t >= lo) & (t < hi)
        err = np.abs(p[m] - t[m])
        out.append(
            {
                "from": lo,
                "to": hi,
                "steps": int(m.sum()),
                "mae": float(err.mean()) if m.any() else None,
                "median_relative": float(np.median(err / np.maximum(t[m], 0.1)))
                if m.any()
                else None,
            }
        )
    return out
