"""One evaluation on disk: results.json, results.md, trajectories.npz and a few episode GIFs.

The GIFs are chosen after the run from the recorded trajectories (their views rendered
again): a mix of successes and failures of different modes, not the first K episodes.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from pirlnav.atomic import write_text_atomic
from pirlnav.config import EnvConfig, SimConfig
from pirlnav.evaluate.evaluator import (
    Agent,
    EpisodeResult,
    Summary,
    evaluate_with_trajectories,
    summarise,
)
from pirlnav.evaluate.failures import MODES, EpisodeLabel, label_failures
from pirlnav.evaluate.trajectory import (
    FILE_NAME,
    FORMAT_VERSION,
    Trajectories,
    save_trajectories,
)
from pirlnav.evaluate.video import film_trajectory
from pirlnav.sim.house import House
from pirlnav.sim.navmesh import build_navgrid
from pirlnav.task.dataset import EpisodeDataset
from pirlnav.task.episodes import scene_name


def pick_videos(success: np.ndarray, labels: list[EpisodeLabel], k: int) -> list[int]:
    """Up to k episode indices: successes and each failure mode in turn (most common mode
    first), the earliest episodes of each group, so K GIFs show what happens, not the first K."""
    groups = [[int(i) for i in np.flatnonzero(np.asarray(success) > 0)]]
    by_mode = {m: [lab.index for lab in labels if lab.mode == m] for m in MODES}
    groups += sorted((g for g in by_mode.values() if g), key=len, reverse=True)
    picked: list[int] = []
    while len(picked) < k and any(groups):
        for g in groups:
            if g and len(picked) < k:
                picked.append(g.pop(0))
    return picked


def write_videos(
    traj: Trajectories,
    labels: list[EpisodeLabel],
    indices: list[int],
    houses: dict[str, House],
    out_dir: Path,
    name: str = "",
) -> list[Path]:
    """GIFs of episodes of a trajectory file (houses by scene name), the decisive step of a
    failure marked, named INDEX-CATEGORY-success.gif or INDEX-CATEGORY-failure-MODE.gif."""
    from pirlnav.sim.categories import GOAL_CATEGORIES

    sim = SimConfig(
        height=int(traj["image_height"]),
        width=int(traj["image_width"]),
        hfov=float(traj["hfov"]),
        camera_height=float(traj["camera_height"]),
    )
    by_index = {lab.index: lab for lab in labels}
    navs: dict[str, object] = {}
    paths = []
    for i in indices:
        house = houses[scene_name(str(traj["scene_id"][i]))]
        if house.name not in navs:
            navs[house.name] = build_navgrid(house)
        r = traj.rows(i)
        rows = {k: traj[k][r] for k in ("position", "yaw", "pitch")}
        lab = by_index.get(i)
        cat = GOAL_CATEGORIES[int(traj["goal_category"][i])]
        film = film_trajectory(
            house,
            navs[house.name],
            rows,
            sim,
            f"{name}: {cat}",
            traj.ragged("goal_instance", "goal_offset", i),
            lab.step if lab else None,
            lab.mode.replace("_", " ") if lab else "",
        )
        tag = f"failure-{lab.mode}" if lab else "success"
        paths.append(film.write(out_dir / f"{i:03d}-{cat}-{tag}.gif"))
    return paths


def run_evaluation(
    agent: Agent,
    name: str,
    dataset: EpisodeDataset,
    houses: list[House],
    out_dir: str | os.PathLike,
    config: EnvConfig | None = None,
    num_episodes: int | None = None,
    videos: int = 0,
    extra: dict | None = None,
) -> tuple[Summary, list[EpisodeResult]]:
    """Evaluate, write results.json / results.md / trajectories.npz (and videos/*.gif)."""
    out_dir = Path(out_dir)
    results, arrays = evaluate_with_trajectories(agent, dataset, houses, config, num_episodes)
    summary = summarise(results)
    save_trajectories(out_dir / FILE_NAME, arrays)
    if videos:
        traj = Trajectories({**arrays, "format_version": np.asarray(FORMAT_VERSION)})
        labels = label_failures(traj)
        picked = pick_videos(traj["success"], labels, videos)
        write_videos(traj, labels, picked, {h.name: h for h in houses}, out_dir / "videos", name)
    payload = {
        "agent": name,
        **(extra or {}),
        **summary.to_json(),
        "episodes_detail": [
            {
                "episode_id": r.episode_id,
                "scene_id": r.scene_id,
                "category": r.category,
                "success": r.success,
                "spl": r.spl,
                "soft_spl": r.soft_spl,
                "distance_to_goal": r.distance_to_goal,
                "num_steps": r.num_steps,
            }
            for r in results
        ],
    }
    write_text_atomic(out_dir / "results.json", json.dumps(payload, indent=1))
    write_text_atomic(out_dir / "results.md", summary.to_markdown(name))
    return summary, results
