"""Generating demonstration datasets: run an expert over a split's episodes, house by house.

Each house's demos are written as one shard, atomically, and the index is rebuilt after every
batch, so an interrupted run leaves a smaller but complete dataset, and running again adds
only the houses that are missing.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from pirlnav.config import EnvConfig, SimConfig, TaskConfig
from pirlnav.experts.demos import (
    MAX_DEMO_STEPS,
    SOURCES,
    Demo,
    Shard,
    demo_meta,
    read_shard,
    shard_paths,
    write_index,
    write_shard,
)
from pirlnav.layout import demos_dir, houses_dir
from pirlnav.sim.agent import STOP
from pirlnav.sim.house import House
from pirlnav.sim.navmesh import build_navgrid
from pirlnav.task.dataset import EpisodeDataset, goal_key
from pirlnav.task.env import ObjectNavEnv
from pirlnav.task.episodes import house_episodes, split_seeds


def unknown_source(source: str) -> ValueError:
    """The error for a source that no expert here makes demos of."""
    return ValueError(
        f"unknown demo source {source!r}; known: sp, fe (hd demos come from `pirlnav teleop`)"
    )


def check_fe_style(fe_style: str) -> None:
    """ValueError (one line) for an FE style that FE_STYLES does not name."""
    from pirlnav.experts.frontier import FE_STYLES

    if fe_style not in FE_STYLES:
        raise ValueError(f"unknown FE style {fe_style!r}; known: {', '.join(FE_STYLES)}")


def make_expert(source: str, env: ObjectNavEnv, seed: int, fe_style: str = "grid"):
    """(act, reset, needs_observations) of a source's expert over `env`: act(obs) gives the
    actions, reset(envs) (or None) forgets finished episodes; `fe_style` names the FE
    expert's settings (experts/frontier.FE_STYLES)."""
    if source == "sp":
        from pirlnav.experts.shortest_path import ShortestPathExpert

        sp = ShortestPathExpert(env)
        return (lambda obs: sp.act()), None, False
    if source == "fe":
        from pirlnav.experts.frontier import FE_STYLES, FrontierExpert

        check_fe_style(fe_style)
        fe = FrontierExpert(env.num_envs, env.config.sim, seed=seed, **FE_STYLES[fe_style])

        def act(obs):
            elevation = env.position[:, 1] - env.start_position[:, 1]
            return fe.act(obs, env.semantic_category(obs["semantic"]), elevation)

        return act, fe.reset, True
    raise unknown_source(source)


def run_expert(
    source: str,
    dataset: EpisodeDataset,
    houses: list[House],
    sim: SimConfig,
    num_envs: int,
    seed: int = 0,
    fe_style: str = "grid",
) -> list[Demo]:
    """Every episode of `dataset` once, driven by the expert; demos in episode order."""
    n = min(num_envs, len(dataset.episodes))
    env = ObjectNavEnv(dataset, houses, EnvConfig(sim=sim, num_envs=n, seed=seed), shuffle=False)
    act, reset, observe = make_expert(source, env, seed, fe_style)
    obs = env.reset()
    if reset is not None:
        reset(np.arange(n))
    T = env.config.task.max_episode_steps
    rows = np.arange(n)
    acts = np.zeros((n, T), np.uint8)
    pos = np.zeros((n, T + 1, 3), np.float32)
    yaw = np.zeros((n, T + 1), np.float32)
    t = np.zeros(n, np.int64)
    pos[:, 0], yaw[:, 0] = env.position, env.yaw
    demos: dict[int, Demo] = {}
    while len(demos) < len(dataset.episodes):
        episode = env.episode_index.copy()
        actions = act(obs)
        # Episodes run a second time (the queue wraps at the end) stop at once: no waste.
        actions[np.isin(episode, list(demos))] = STOP
        obs, _, done, info = env.step(actions, observe=observe)
        acts[rows, t] = actions
        t += 1
        pos[rows, t], yaw[rows, t] = info["position"], info["yaw"]
        for e in np.flatnonzero(done):
            i = int(episode[e])
            if i not in demos and t[e] <= MAX_DEMO_STEPS:
                demos[i] = Demo(
                    dataset.episodes[i],
                    acts[e, : t[e]].copy(),
                    pos[e, : t[e] + 1].copy(),
                    yaw[e, : t[e] + 1].copy(),
                    bool(info["success"][e]),
                )
        t[done] = 0
        pos[done, 0], yaw[done, 0] = env.position[done], env.yaw[done]
        if reset is not None and done.any():
            reset(np.flatnonzero(done))
    return [demos[i] for i in range(len(dataset.episodes))]


def collect_demos(
    source: str,
    split: str,
    preset: str,
    num: int,
    data_dir: str | os.PathLike = "data",
    per_house: int = 20,
    num_envs: int = 32,
    resolution: int = 64,
    keep_failed: bool = False,
    houses_per_batch: int | None = None,
    progress: bool = True,
    fe_style: str | None = None,
    benchmark: str = "v2",
) -> Path:
    """Make (or complete) a dataset of `num` demos in the houses of `benchmark`, with its
    episode sampler, from train house 0 on (RL's episodes start past them: Benchmark.
    rl_house_start); returns its folder.

    `houses_per_batch` houses run together (default: enough for two episodes per env, at
    least 4, so few episodes per house still fill the envs); `fe_style` defaults to the
    benchmark's (v1 `grid`, v2 `stairs`)."""
    from tqdm import tqdm

    from pirlnav.sim.generate import load_or_generate
    from pirlnav.task.benchmark import get_benchmark

    if source not in SOURCES or source == "hd":
        raise unknown_source(source)
    fe_style = fe_style or get_benchmark(benchmark).fe_style
    if num < 1 or per_house < 1 or num_envs < 1 or resolution < 8:
        raise ValueError("--num, --per-house and --envs must be at least 1, --resolution 8")
    if source == "fe":
        check_fe_style(fe_style)
    bench = get_benchmark(benchmark)
    folder = demos_dir(data_dir, source, preset, split, bench.name)
    if houses_per_batch is None:
        houses_per_batch = max(4, -(-2 * num_envs // per_house))
    sim = SimConfig(height=resolution, width=resolution)
    cfg = bench.episode_config(per_house)
    had_meta = demo_meta(folder)
    had = had_meta.get("episodes_per_house", per_house)
    if had != per_house:  # completing a dataset: it must be the same kind of dataset
        raise ValueError(
            f"{folder}: its demos were made with --per-house {had}, not "
            f"{per_house}; use --per-house {had}, or another --data-dir"
        )
    had_style = had_meta.get("fe_style", "grid") if had_meta else fe_style
    if source == "fe" and had_style != fe_style:
        raise ValueError(
            f"{folder}: its demos were made with --fe-style {had_style}, not "
            f"{fe_style}; use --fe-style {had_style}, or another --data-dir"
        )
    shards = [read_shard(p) for p in shard_paths(folder)]
    done_seeds = {s.seed for s in shards}
    total = sum(len(s.demos) for s in shards)
    extra = {
        "preset": preset,
        "resolution": resolution,
        "keep_failed": keep_failed,
        "episodes_per_house": per_house,
    }
    if bench.name != "v1":  # v1's meta.json stays as it was
        extra["benchmark"] = bench.name
    if source == "fe":
        extra["fe_style"] = fe_style
    bar = tqdm(
        total=num,
        initial=min(total, num),
        desc=f"demos {source}/{preset}/{split}",
        unit="demo",
        disable=None if progress else True,
        dynamic_ncols=True,
    )
    # demos stay in the train houses before RL's (Benchmark.rl_house_start), so no RL episode
    # is a demo's; the other splits have no RL houses
    last = bench.rl_house_start if split == "train" and bench.rl_house_start else 1_000_000
    seeds = iter(s for s in split_seeds(split, last) if s not in done_seeds)
    cache = houses_dir(data_dir)
    while total < num:
        batch = []
        for seed in seeds:
            house = load_or_generate(cache, preset, seed, version=bench.generator)
            eps, goals = house_episodes(
                house, build_navgrid(house), sim, TaskConfig(), cfg, categories=None
            )
            if eps:
                batch.append((house, eps, goals))
            if len(batch) == houses_per_batch:
                break
        if not batch:
            break
        dataset = EpisodeDataset([e for _, eps, _ in batch for e in eps])
        for house, eps, goals in batch:
            for cat, g in goals.items():
                dataset.goals_by_category[goal_key(eps[0].scene_id, cat)] = g
        demos = run_expert(
            source, dataset, [h for h, _, _ in batch], sim, num_envs, seed=total, fe_style=fe_style
        )
        start = 0
        for house, eps, goals in batch:
            mine = demos[start : start + len(eps)]
            start += len(eps)
            if total >= num:
                break
            kept = [d for d in mine if d.success or keep_failed][: max(num - total, 0)]
            keys = {goal_key(eps[0].scene_id, c): g for c, g in goals.items()}
            shard = Shard(house.name, house.seed, kept, keys, len(mine))
            write_shard(folder, shard)
            shards.append(shard)
            total += len(kept)
            bar.update(min(len(kept), max(num - bar.n, 0)))
        write_index(folder, split, source, shards, extra)
    bar.close()
    if not (folder / "index.npz").exists():
        write_index(folder, split, source, shards, extra)
    return folder
