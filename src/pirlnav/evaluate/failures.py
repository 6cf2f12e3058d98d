"""Failure modes of ObjectNav episodes, labelled from recorded trajectories (paper section 7).

The paper annotates 592 failed episodes by hand; here the simulator's ground truth (instances
in view, geodesic distances, floors, collisions) labels every failed episode. Each failed
episode gets exactly one mode, the first of MODES (the order of precedence) whose test holds,
plus `flags`: every other mode whose test holds and a few extra observations. Successful
episodes are never labelled. Definitions and thresholds: docs/failures.md, FailureConfig.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from pirlnav.evaluate.trajectory import Trajectories, cells_of
from pirlnav.sim.agent import STOP
from pirlnav.sim.categories import CATEGORY_ID, GOAL_CATEGORIES, SIMILAR_CATEGORIES

MODES: tuple[str, ...] = (
    "inter_floor",
    "semantic_confusion",
    "last_mile",
    "recognition",
    "early_stop",
    "looping",
    "exploration",
)
"""Failure modes in their order of precedence (the first that applies is the label)."""

MODE_NAMES = {
    "inter_floor": "inter-floor navigation",
    "semantic_confusion": "semantic confusion",
    "last_mile": "last-mile navigation",
    "recognition": "recognition failure",
    "early_stop": "early stop",
    "looping": "looping",
    "exploration": "exploration failure",
}

EXTRA_FLAGS = (
    "repeated_collisions_near_goal",
    "step_limit",
    "unannotated_goal_in_view",
    "goal_seen",
)


@dataclass(frozen=True)
class FailureConfig:
    """Thresholds of the failure tests (documented defaults; docs/failures.md)."""

    min_view_share: float = 0.01
    """An instance is "in view" when it covers at least this share of the image (41 pixels
    at 64x64) ..."""
    max_view_distance: float = 3.0
    """... and its mean depth over those pixels is at most this (m)."""
    last_mile_distance: float = 1.0
    """Last mile: the agent came within this geodesic distance (m) of a view point."""
    repeated_collisions: int = 3
    """Collisions within last_mile_distance of a view point that count as repeated."""
    confusion_distance: float = 1.0
    """Semantic confusion: at STOP a similar distractor is within this distance (m) of the
    agent's footprint, or in view (as above) at most max_view_distance away."""
    early_stop_distance: float = 2.0
    """Early stop: STOP at least this geodesic distance (m) from every view point."""
    loop_revisit_share: float = 0.5
    """Looping: at least this share of the agent's moves between floor cells enter a cell
    it had visited before ..."""
    loop_min_moves: int = 10
    """... over at least this many moves between cells ..."""
    loop_max_coverage: float = 0.5
    """... while it visited under this share of the reachable cells (area left unexplored)."""


@dataclass
class EpisodeLabel:
    """The label of one failed episode."""

    index: int
    """Position of the episode in the evaluation."""
    episode_id: str
    mode: str
    flags: list[str] = field(default_factory=list)
    step: int = 0
    """The decisive step (what the GIF marks): see `decisive_step`."""
    scene_id: str = ""

    @property
    def key(self) -> str:
        """`scene_id/episode_id`: Habitat numbers episodes per content file, so an id alone
        does not name an episode across scenes."""
        return f"{self.scene_id}/{self.episode_id}"


@dataclass
class EpisodeFacts:
    """What the tests read, computed once from an episode's trajectory."""

    stopped: bool
    final_distance: float
    min_distance: float
    min_distance_step: int
    goal_seen_step: int
    """First step an annotated goal instance is in view (-1: never)."""
    unannotated_goal_in_view: bool
    confusion: bool
    confusion_step: int
    collisions_near_goal: int
    inter_floor: bool
    looping: bool
    first_revisit_step: int
    num_steps: int
    step_limit: bool


def episode_facts(traj: Trajectories, i: int, cfg: FailureConfig) -> EpisodeFacts:
    """The facts of episode i of a trajectory file."""
    r = traj.rows(i)
    action = traj["action"][r]
    dist = traj["distance"][r].astype(np.float64)
    floor = traj["floor"][r]
    n_steps = len(action) - 1
    stopped = n_steps > 0 and int(action[n_steps - 1]) == STOP
    goal_cat = int(traj["goal_category"][i])
    goals = traj.ragged("goal_instance", "goal_offset", i)
    v = traj.views(i)
    pixels = int(traj["image_height"]) * int(traj["image_width"])
    visible = (v["pixels"] >= cfg.min_view_share * pixels) & (
        v["distance"] <= cfg.max_view_distance
    )
    is_goal = v["category"] == goal_cat
    annotated = np.isin(v["instance"], goals)
    seen_rows = v["row"][visible & is_goal & annotated]
    similar = [CATEGORY_ID[c] for c in SIMILAR_CATEGORIES[GOAL_CATEGORIES[goal_cat]]]
    stop_row = n_steps - 1
    facing = bool(np.any(visible & np.isin(v["category"], similar) & (v["row"] == stop_row)))
    near_cat = traj.ragged("end_near_category", "end_near_offset", i)
    near_d = traj.ragged("end_near_distance", "end_near_offset", i)
    near = bool(np.any(np.isin(near_cat, similar) & (near_d <= cfg.confusion_distance)))
    success_distance = float(traj["success_distance"])
    final = float(dist[-1])
    collided = traj["collided"][r]
    close = dist <= cfg.last_mile_distance
    start_floor, goal_floor = int(traj["start_floor"][i]), int(traj["goal_floor"][i])
    # Looping: moves between floor cells that enter a cell visited before.
    cells = cells_of(traj["position"][r], floor, float(traj["cell_size"]))
    change = np.flatnonzero(np.any(cells[1:] != cells[:-1], axis=1)) + 1
    seq = cells[np.concatenate([[0], change])]
    _, first = np.unique(seq, axis=0, return_index=True)
    revisit = np.ones(len(seq), bool)
    revisit[first] = False
    moves = len(seq) - 1
    coverage = len(first) / max(int(traj["reachable_cells"][i]), 1)
    looping = (
        moves >= cfg.loop_min_moves
        and revisit[1:].mean() >= cfg.loop_revisit_share
        and coverage < cfg.loop_max_coverage
    )
    step_of_move = np.concatenate([[0], change])
    revisits = np.flatnonzero(revisit)
    return EpisodeFacts(
        stopped=bool(stopped),
        final_distance=final,
        min_distance=float(dist.min()),
        min_distance_step=int(np.argmin(dist)),
        goal_seen_step=int(seen_rows.min()) if len(seen_rows) else -1,
        unannotated_goal_in_view=bool(np.any(visible & is_goal & ~annotated)),
        confusion=bool(stopped and (facing or near) and final > success_distance),
        confusion_step=max(stop_row, 0),
        collisions_near_goal=int(np.sum(collided & close)),
        inter_floor=goal_floor != start_floor and not bool(np.any(floor == goal_floor)),
        looping=bool(looping),
        first_revisit_step=int(step_of_move[revisits[0]]) if len(revisits) else n_steps,
        num_steps=n_steps,
        step_limit=not stopped and n_steps >= int(traj["max_episode_steps"]),
    )


def mode_tests(f: EpisodeFacts, cfg: FailureConfig, success_distance: float) -> dict[str, bool]:
    """Which mode tests hold for an episode's facts (docs/failures.md)."""
    return {
        "inter_floor": f.inter_floor,
        "semantic_confusion": f.confusion,
        "last_mile": f.min_distance <= cfg.last_mile_distance,
        "recognition": f.goal_seen_step >= 0 and f.min_distance > success_distance,
        "early_stop": f.stopped
        and f.goal_seen_step < 0
        and f.final_distance >= cfg.early_stop_distance,
        "looping": f.looping,
        "exploration": True,
    }


def decisive_step(mode: str, f: EpisodeFacts) -> int:
    """The step that shows a mode: closest approach (inter-floor, last mile), the first sight
    of the goal (recognition), the STOP (semantic confusion, early stop), the first return to
    a visited cell (looping), the last step (exploration)."""
    return {
        "inter_floor": f.min_distance_step,
        "semantic_confusion": f.confusion_step,
        "last_mile": f.min_distance_step,
        "recognition": max(f.goal_seen_step, 0),
        "early_stop": max(f.num_steps - 1, 0),
        "looping": f.first_revisit_step,
        "exploration": f.num_steps,
    }[mode]


def label_episode(
    traj: Trajectories, i: int, cfg: FailureConfig | None = None
) -> EpisodeLabel | None:
    """The label of episode i, or None when it succeeded."""
    cfg = cfg or FailureConfig()
    if float(traj["success"][i]) > 0:
        return None
    f = episode_facts(traj, i, cfg)
    tests = mode_tests(f, cfg, float(traj["success_distance"]))
    mode = next(m for m in MODES if tests[m])
    flags = [m for m in MODES if tests[m] and m not in (mode, "exploration")]
    extra = {
        "repeated_collisions_near_goal": f.collisions_near_goal >= cfg.repeated_collisions,
        "step_limit": f.step_limit,
        "unannotated_goal_in_view": f.unannotated_goal_in_view,
        "goal_seen": f.goal_seen_step >= 0,
    }
    flags += [k for k in EXTRA_FLAGS if extra[k]]
    return EpisodeLabel(
        i, str(traj["episode_id"][i]), mode, flags, decisive_step(mode, f), str(traj["scene_id"][i])
    )


def label_failures(traj: Trajectories, cfg: FailureConfig | None = None) -> list[EpisodeLabel]:
    """Labels of every failed episode, in evaluation order."""
    labels = (label_episode(traj, i, cfg) for i in range(traj.num_episodes))
    return [lab for lab in labels if lab is not None]


def summarise_failures(
    traj: Trajectories,
    labels: list[EpisodeLabel],
    examples: int = 5,
    cfg: FailureConfig | None = None,
) -> dict:
    """failures.json's body: counts, shares and example ids per mode (they sum to the failed
    count), and the label of every failed episode."""
    failed = len(labels)
    modes = {}
    for m in MODES:
        ids = [lab.key for lab in labels if lab.mode == m]
        modes[m] = {
            "count": len(ids),
            "share": len(ids) / failed if failed else 0.0,
            "examples": ids[:examples],
        }
    return {
        "episodes": traj.num_episodes,
        "failed": failed,
        "modes": modes,
        "per_episode": [
            {
                "scene_id": lab.scene_id,
                "episode_id": lab.episode_id,
                "mode": lab.mode,
                "flags": lab.flags,
            }
            for lab in labels
        ],
        "precedence": list(MODES),
        "thresholds": asdict(cfg or FailureConfig()),
        "dataset_checks": {
            "missing_annotations": "cannot happen: every goal instance is annotated by "
            "construction (view points are computed from the voxels)",
            "navmesh_failures": "cannot happen: the navigation grid is built from the same "
            "voxels the agent moves in",
            "view_points": int(np.sum(traj["view_points"])),
            "unreachable_view_points": int(np.sum(traj["unreachable_view_points"])),
        },
    }
