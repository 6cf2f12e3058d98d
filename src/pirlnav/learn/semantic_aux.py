"""An auxiliary loss for BC: say from the visual features which objects the frame shows.

Not in the paper (docs/agent-v1.md, "An auxiliary semantic loss"). During BC the replayed envs
render each frame's semantic instances anyway; from them, for every object category (the six
goals and the twelve distractors, `sim.categories`), two labels: the category covers at least
`VISIBLE_FRACTION` of the frame (in sight), and at least `NEAR_FRACTION` (close, as it is
where the agent should STOP). A linear head on the policy's visual features predicts them
(binary cross-entropy), and its weight times that loss is added to BC's. The head lives in the
trainer, not the policy: checkpoints load into `eval` and `finetune` as before, and RL (whose
encoder is frozen) keeps what the encoder learnt from it.
"""

from __future__ import annotations

import numba
import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from pirlnav.sim.categories import DISTRACTOR_CATEGORIES, GOAL_CATEGORIES

NUM_OBJECT_CATEGORIES = len(GOAL_CATEGORIES) + len(DISTRACTOR_CATEGORIES)
"""Category ids 0 .. NUM_OBJECT_CATEGORIES - 1 are objects (goals, then distractors)."""
VISIBLE_FRACTION = 0.005
"""Share of the frame's pixels from which a category counts as in sight (20 px at 64x64)."""
NEAR_FRACTION = 0.1
"""Share of the frame's pixels from which a category counts as close."""
NUM_TARGETS = 2 * NUM_OBJECT_CATEGORIES


def semantic_targets(counts: np.ndarray, pixels: int) -> np.ndarray:
    """(N, NUM_TARGETS) float32 labels from per-frame pixel counts of each object category
    (N, NUM_OBJECT_CATEGORIES) out of `pixels`: in sight (>= VISIBLE_FRACTION), then close
    (>= NEAR_FRACTION)."""
    share = counts / pixels
    return np.concatenate([share >= VISIBLE_FRACTION, share >= NEAR_FRACTION], 1).astype(np.float32)


@numba.njit(cache=True, nogil=True)
def _object_pixel_counts(semantic, house, offset, table, k):
    n = semantic.shape[0]
    counts = np.zeros((n, k), np.int64)
    flat = semantic.reshape(n, -1)
    for e in range(n):
        lo, hi = offset[house[e]], offset[house[e] + 1]
        for p in range(flat.shape[1]):
            i = lo + flat[e, p]
            if i < lo or i >= hi:
                raise IndexError("an instance id is not one of its house's instances")
            c = table[i]
            if 0 <= c < k:
                counts[e, c] += 1
    return counts


def object_pixel_counts(env, semantic: np.ndarray) -> np.ndarray:
    """(N, NUM_OBJECT_CATEGORIES) pixels of each object category in the instance images
    (N, H, W) of `env`'s envs in their current houses; one pass, no per-pixel category image
    (written with numba: numpy's lookup and bincount took ~9% of a BC update)."""
    return _object_pixel_counts(
        np.ascontiguousarray(semantic),
        env.house,
        env.category_offset,
        env.category_table,
        NUM_OBJECT_CATEGORIES,
    )


class SemanticHead(nn.Module):
    """Linear(visual_size, NUM_TARGETS): logits of `semantic_targets` from visual features."""

    def __init__(self, visual_size: int, generator: torch.Generator | None = None) -> None:
        super().__init__()
        self.fc = nn.Linear(visual_size, NUM_TARGETS)
        g = generator or torch.Generator().manual_seed(0)
        with torch.no_grad():
            nn.init.normal_(self.fc.weight, std=0.01, generator=g)
            self.fc.bias.zero_()

    def forward(self, features: Tensor) -> Tensor:
        return self.fc(features)


def semantic_loss(head: SemanticHead, features: Tensor, targets: Tensor) -> Tensor:
    """Mean binary cross-entropy of the head's logits on features (B, F) against targets (B, K)."""
    return F.binary_cross_entropy_with_logits(head(features.float()), targets.float())
