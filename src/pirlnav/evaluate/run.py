"""One evaluation on disk: results.json, results.md and a few episode videos."""

from __future__ import annotations

import json
import os
from pathlib import Path

from pirlnav.atomic import write_text_atomic
from pirlnav.config import EnvConfig
from pirlnav.evaluate.evaluator import (
    Agent,
    EpisodeResult,
    Summary,
    evaluate,
    summarise,
)
from pirlnav.evaluate.video import EpisodeFilm
from pirlnav.sim.house import House
from pirlnav.sim.navmesh import build_navgrid
from pirlnav.task.dataset import EpisodeDataset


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
    """Evaluate, write results.json / results.md (and videos/*.gif) into out_dir."""
    out_dir = Path(out_dir)
    by_name = {h.name: h for h in houses}
    films: dict[int, EpisodeFilm] = {}
    navs: dict[str, object] = {}

    def film(env, obs):
        for e in range(env.num_envs):
            i = int(env.episode_index[e])
            if i >= videos:
                continue
            if i not in films:
                ep = env.dataset.episodes[i]
                house = by_name[os.path.basename(ep.scene_id)]
                if house.name not in navs:
                    navs[house.name] = build_navgrid(house)
                films[i] = EpisodeFilm(house, navs[house.name], f"{name}: {ep.object_category}")
            if len(films[i].frames) <= env.steps[e]:
                films[i].add(obs["rgb"][e], env.position[e], float(env.yaw[e]))

    results = evaluate(agent, dataset, houses, config, num_episodes, record_paths=True,
                       on_step=film if videos else None)  # fmt: skip
    summary = summarise(results)
    for i, f in films.items():
        r = results[i]
        tag = "success" if r.success else "failure"
        f.write(out_dir / "videos" / f"{i:03d}-{r.category}-{tag}.gif")
    payload = {"agent": name, **(extra or {}), **summary.to_json(),
               "episodes_detail": [{"episode_id": r.episode_id, "scene_id": r.scene_id,
                                    "category": r.category, "success": r.success, "spl": r.spl,
                                    "soft_spl": r.soft_spl, "distance_to_goal": r.distance_to_goal,
                                    "num_steps": r.num_steps} for r in results]}  # fmt: skip
    write_text_atomic(out_dir / "results.json", json.dumps(payload, indent=1))
    write_text_atomic(out_dir / "results.md", summary.to_markdown(name))
    return summary, results
