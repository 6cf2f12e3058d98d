"""How well a policy imitates its expert: per-action accuracy and per-step agreement on demos.

Each demo is replayed once with teacher forcing (the env takes the demo's action, as in BC)
while the policy reads the same observations with its recurrent state carried along the demo;
at every step its argmax action is compared with the expert's. Run on held-out demos (houses
BC never saw) it separates "cannot imitate" from "imitates, but imitation does not transfer".
The policy runs wherever its weights are (CPU or CUDA); the scoring is numpy on the CPU.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import torch

from pirlnav.config import EnvConfig, SimConfig
from pirlnav.experts.demos import DemoDataset
from pirlnav.experts.replay import DemoReplayer
from pirlnav.learn.distance_aux import distance_errors
from pirlnav.policy.net import obs_to_tensors
from pirlnav.sim.agent import ACTION_NAMES, STOP
from pirlnav.sim.house import House

NUM_POLICY_ACTIONS = 6
PHASE_BINS = (0.0, 0.25, 0.5, 0.75, 1.0001)
"""Bins of the position in a demo (step / length) for agreement along demos."""


@dataclass
class ForcedStep:
    """One step of a teacher-forced replay, for the envs whose demo is scored (first pass)."""

    demo: np.ndarray
    """(k,) demo index."""
    step: np.ndarray
    """(k,) step within the demo (0: the first action)."""
    expert: np.ndarray
    """(k,) the demo's action."""
    previous: np.ndarray
    """(k,) the demo's previous action (-1 at the first step)."""
    logits: np.ndarray
    """(k, actions) the policy's logits, float64."""
    value: np.ndarray
    """(k,) the critic's value estimate."""
    distance: np.ndarray
    """(k,) the geodesic distance (m) to the goal from the pose observed."""
    estimate: np.ndarray | None
    """(k,) the policy's distance head's estimate of it (m); None without a head."""
    ended: list[int]
    """Demos whose last step this was."""

    @property
    def probabilities(self) -> np.ndarray:
        """(k, actions) the policy's action probabilities (softmax of `logits`)."""
        p = np.exp(self.logits - self.logits.max(-1, keepdims=True))
        return p / p.sum(-1, keepdims=True)


@torch.no_grad()
def teacher_forced(
    policy, demos: DemoDataset, houses: list[House], num_envs: int = 16
) -> Iterator[ForcedStep]:
    """Replay every demo once with teacher forcing (the env takes the demo's action) while the
    policy reads the same observations, its recurrent state carried along each demo; one
    ForcedStep per env step, covering each demo step exactly once."""
    size = policy.cfg.image_size
    n = min(num_envs, len(demos))
    rep = DemoReplayer(
        demos, houses, EnvConfig(sim=SimConfig(height=size, width=size), num_envs=n), shuffle=False
    )
    device = policy.device
    hidden = policy.initial_hidden(n)
    masks = torch.zeros(n, device=device)
    idx = rep.env.episode_index.copy()
    started = set(idx.tolist())
    counting = np.ones(n, bool)  # an env replaying a demo a second time is not scored
    scored: set[int] = set()
    while len(scored) < len(demos):
        step_in = rep.step_in_demo.copy()
        want, prev = rep.actions(), rep.previous_actions()
        obs = obs_to_tensors({k: rep.obs[k] for k in policy.obs_keys}, device)
        x = policy.embed(obs, torch.from_numpy(np.maximum(prev, 0)).to(device), masks)
        logits, value, hidden, state = policy.heads_and_state(x[None], masks[None], hidden)
        distance = rep.env.distance.copy()
        estimate = None
        if policy.cfg.distance_head:
            estimate = torch.expm1(policy.goal_distance(state[0])).double().cpu().numpy()
        _, _, done, _ = rep.step()
        masks = torch.from_numpy((~done).astype(np.float32)).to(device)
        c = counting.copy()
        ended = [int(idx[e]) for e in np.flatnonzero(done & c)]
        scored.update(ended)
        for e in np.flatnonzero(done):
            new = int(rep.env.episode_index[e])
            counting[e] = new not in started
            started.add(new)
        yield ForcedStep(
            idx[c],
            step_in[c],
            want[c],
            prev[c],
            logits[0][c].double().cpu().numpy(),
            value[0][c].reshape(-1).double().cpu().numpy(),
            distance[c],
            None if estimate is None else estimate[c],
            ended,
        )
        idx = rep.env.episode_index.copy()


def demo_agreement(policy, demos: DemoDataset, houses: list[House], num_envs: int = 16) -> dict:
    """Replay every demo once (teacher_forced); returns accuracy overall, per expert action
    (with the confusion matrix, rows the expert's action, columns the policy's), on inflection
    and other steps, and along the demo (quarters of its length); and STOP's calibration: its
    mean probability at the expert's other steps and at the expert's STOP, and
    `no_early_stop`, the mean over demos of the chance that a policy sampling its actions
    never STOPs along the expert's path. A policy with a distance head also gets
    `distance_head`: its error by true distance (learn/distance_aux.distance_errors)."""
    lengths = np.diff(demos.offsets)
    confusion = np.zeros((NUM_POLICY_ACTIONS, NUM_POLICY_ACTIONS), np.int64)
    phase_hits = np.zeros(len(PHASE_BINS) - 1)
    phase_count = np.zeros(len(PHASE_BINS) - 1)
    infl = np.zeros((2, 2), np.int64)  # [inflection step?][policy agrees?]
    # STOP calibration: the policy's STOP probability where the expert walks on, and the chance
    # that a policy sampling its actions does not STOP anywhere along the expert's path.
    no_stop_log = np.zeros(len(demos))
    walk_stop_p: list[float] = []
    goal_stop_p: list[float] = []
    survive: list[float] = []
    estimates: list[np.ndarray] = []
    distances: list[np.ndarray] = []
    scored = 0
    for f in teacher_forced(policy, demos, houses, num_envs):
        if f.estimate is not None:
            estimates.append(f.estimate)
            distances.append(f.distance)
        want, got = f.expert, f.logits.argmax(-1)
        p_stop = f.probabilities[:, STOP]
        hit = want == got
        walking = want != STOP
        no_stop_log[f.demo[walking]] += np.log1p(-np.minimum(p_stop[walking], 1 - 1e-12))
        walk_stop_p.extend(p_stop[walking].tolist())
        goal_stop_p.extend(p_stop[want == STOP].tolist())
        np.add.at(confusion, (want, got), 1)
        phase = np.digitize(f.step / lengths[f.demo], PHASE_BINS) - 1
        np.add.at(phase_hits, phase, hit)
        np.add.at(phase_count, phase, 1)
        is_infl = (f.step == 0) | (want != f.previous)
        np.add.at(infl, (is_infl.astype(int), hit.astype(int)), 1)
        survive.extend(float(np.exp(no_stop_log[d])) for d in f.ended)
        scored += len(f.ended)
    total = confusion.sum()
    extra = {}
    if estimates:  # the goal-distance head's error along the demos (learn/distance_aux.py)
        extra["distance_head"] = distance_errors(
            np.concatenate(estimates), np.concatenate(distances)
        )
    per_action = {
        ACTION_NAMES[a]: {
            "steps": int(confusion[a].sum()),
            "accuracy": float(confusion[a, a] / max(confusion[a].sum(), 1)),
        }
        for a in range(NUM_POLICY_ACTIONS)
        if confusion[a].sum()
    }
    return {
        "demos": scored,
        "steps": int(total),
        "accuracy": float(np.trace(confusion) / max(total, 1)),
        "per_action": per_action,
        "confusion": confusion.tolist(),
        "inflection_accuracy": float(infl[1, 1] / max(infl[1].sum(), 1)),
        "other_accuracy": float(infl[0, 1] / max(infl[0].sum(), 1)),
        "along_demo": [
            {
                "from": PHASE_BINS[i],
                "to": min(PHASE_BINS[i + 1], 1.0),
                "accuracy": float(phase_hits[i] / max(phase_count[i], 1)),
            }
            for i in range(len(PHASE_BINS) - 1)
        ],
        "stop_probability_walking": float(np.mean(walk_stop_p)) if walk_stop_p else 0.0,
        "stop_probability_at_goal": float(np.mean(goal_stop_p)) if goal_stop_p else 0.0,
        "no_early_stop": float(np.mean(survive)) if survive else 0.0,
        **extra,
    }
