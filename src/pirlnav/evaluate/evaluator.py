"""Running an agent on a split's episodes and aggregating Habitat's metrics.

An agent is anything with `reset(envs)` and `act(obs, env) -> actions`: a trained policy, a
scripted baseline or an expert. Each episode of the split runs exactly once, batched over
environments; results come back per episode and aggregated overall and per goal category
with 95% confidence intervals clustered by house (evaluate/intervals.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from pirlnav.config import EnvConfig
from pirlnav.sim.agent import MOVE_FORWARD, STOP
from pirlnav.sim.categories import GOAL_CATEGORIES
from pirlnav.sim.house import House
from pirlnav.task.dataset import EpisodeDataset
from pirlnav.task.env import ObjectNavEnv

METRICS = ("success", "spl", "soft_spl", "distance_to_goal")


class Agent(Protocol):
    """What the evaluator drives."""

    def reset(self, envs: np.ndarray) -> None:
        """Forget the memory of these envs (their episodes start)."""

    def act(self, obs: dict, env: ObjectNavEnv) -> np.ndarray:
        """Actions (N,) for the observations."""


@dataclass
class EpisodeResult:
    """Metrics of one finished episode."""

    episode_id: str
    scene_id: str
    category: str
    success: float
    spl: float
    soft_spl: float
    distance_to_goal: float
    num_steps: int
    path: np.ndarray | None = None
    """float (T + 1, 3) positions, when recorded."""


def mean_ci(values: np.ndarray) -> tuple[float, float]:
    """Mean and the half-width of its 95% normal interval over episodes taken as independent
    (0 for one value): kept beside the clustered one as `ci95_episodes`, to show what
    ignoring the houses hides."""
    v = np.asarray(values, np.float64)
    if len(v) == 0:
        return float("nan"), float("nan")
    half = 1.96 * v.std(ddof=1) / math.sqrt(len(v)) if len(v) > 1 else 0.0
    return float(v.mean()), float(half)


INTERVAL = "95%, clustered by house (cluster-robust SE, t with houses - 1 df)"
"""How Summary's intervals are made, as results.json says."""


@dataclass
class Summary:
    """Aggregated metrics: {metric: (mean, ci95 clustered by house)} overall and per category;
    `overall_episodes` the same with episodes taken as independent."""

    episodes: int
    overall: dict[str, tuple[float, float]]
    per_category: dict[str, dict[str, tuple[float, float]]] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)
    houses: int = 0
    overall_episodes: dict[str, tuple[float, float]] = field(default_factory=dict)

    def to_json(self) -> dict:
        """A JSON-ready dict."""

        def pack(d, iid=None):
            return {
                k: {"mean": m, "ci95": c, **({"ci95_episodes": iid[k][1]} if iid else {})}
                for k, (m, c) in d.items()
            }

        from pirlnav.evaluate.intervals import json_safe

        return json_safe(
            {
                "episodes": self.episodes,
                "houses": self.houses,
                "interval": INTERVAL,
                "overall": pack(self.overall, self.overall_episodes),
                "per_category": {
                    c: {"episodes": self.counts[c], **pack(d)} for c, d in self.per_category.items()
                },
            }
        )

    def to_markdown(self, title: str = "") -> str:
        """The results as a Markdown table (percentages for success, SPL, soft SPL)."""

        def cell(metric, mc):
            m, c = mc
            scale, digits = (1, 2) if metric == "distance_to_goal" else (100, 1)
            half = f"{scale * c:.{digits}f}" if c == c else "—"  # one house: no interval
            return f"{scale * m:.{digits}f} ± {half}"

        head = "| | episodes | success (%) | SPL (%) | soft SPL (%) | distance to goal (m) |"
        note = f"{self.episodes} episodes in {self.houses} houses; ± is the {INTERVAL}."
        lines = ([f"### {title}", ""] if title else []) + [note, "", head, "|" + " --- |" * 6]
        rows = [("all", self.episodes, self.overall)] + [
            (c, self.counts[c], d) for c, d in self.per_category.items()
        ]
        for name, n, d in rows:
            lines.append(f"| {name} | {n} | " + " | ".join(cell(k, d[k]) for k in METRICS) + " |")
        return "\n".join(lines) + "\n"


def summarise(results: list[EpisodeResult]) -> Summary:
    """Aggregate episode results (95% intervals clustered by house, evaluate/intervals.py)."""
    from pirlnav.evaluate.intervals import clustered_ci

    def agg(rs):
        houses = np.array([r.scene_id for r in rs])
        return {k: clustered_ci(np.array([getattr(r, k) for r in rs]), houses) for k in METRICS}

    per_cat = {}
    counts = {}
    for c in GOAL_CATEGORIES:
        rs = [r for r in results if r.category == c]
        if rs:
            per_cat[c] = agg(rs)
            counts[c] = len(rs)
    iid = {k: mean_ci(np.array([getattr(r, k) for r in results])) for k in METRICS}
    return Summary(
        len(results), agg(results), per_cat, counts, len({r.scene_id for r in results}), iid
    )


def evaluate(
    agent: Agent,
    dataset: EpisodeDataset,
    houses: list[House],
    config: EnvConfig | None = None,
    num_episodes: int | None = None,
    record_paths: bool = False,
    on_step=None,
) -> list[EpisodeResult]:
    """Run `agent` once on each of the first `num_episodes` episodes of `dataset`.

    `on_step(env, obs)`, when given, sees every observation before the agent acts on it.
    """
    results, _ = _run(agent, dataset, houses, config, num_episodes, record_paths, on_step, False)
    return results


def evaluate_with_trajectories(
    agent: Agent,
    dataset: EpisodeDataset,
    houses: list[House],
    config: EnvConfig | None = None,
    num_episodes: int | None = None,
) -> tuple[list[EpisodeResult], dict[str, np.ndarray]]:
    """`evaluate` that also records every step (evaluate.trajectory): the results and the
    arrays of trajectories.npz (with each episode's context and the render settings)."""
    return _run(agent, dataset, houses, config, num_episodes, True, None, True)


def _run(agent, dataset, houses, config, num_episodes, record_paths, on_step, record):
    """The evaluation loop; with `record`, also the trajectory arrays (else None)."""
    from pirlnav.evaluate.trajectory import CELL_SIZE, TrajectoryRecorder, episode_context

    eps = dataset.episodes[: num_episodes or len(dataset.episodes)]
    subset = EpisodeDataset(eps, dataset.goals_by_category)
    config = config or EnvConfig()
    n = min(config.num_envs, len(eps))
    env = ObjectNavEnv(
        subset, houses, EnvConfig(config.sim, config.task, n, config.seed), shuffle=False
    )
    obs = env.reset()
    agent.reset(np.arange(n))
    recorder = TrajectoryRecorder(env) if record else None
    paths = [[env.position[e].copy()] for e in range(n)]
    results: dict[int, EpisodeResult] = {}
    # Once the queue wraps, an env may start an episode again (even one still running in
    # another env): only each episode's first start counts; repeats STOP at once.
    started = set(env.episode_index.tolist())
    counted = np.ones(n, bool)
    while len(results) < len(eps):
        episode = env.episode_index.copy()
        if on_step is not None:
            on_step(env, obs)
        seen = recorder.before(obs) if recorder else None
        actions = np.asarray(agent.act(obs, env), np.int64)
        actions[~counted] = STOP
        obs, _, done, info = env.step(actions)
        if recorder:
            recorder.after(seen, actions, info, done, counted)
        if record_paths:
            for e in range(n):
                paths[e].append(info["position"][e].copy())
        for e in np.flatnonzero(done):
            i = int(episode[e])
            if counted[e]:
                ep = eps[i]
                results[i] = EpisodeResult(
                    ep.episode_id,
                    ep.scene_id,
                    ep.object_category,
                    float(info["success"][e]),
                    float(info["spl"][e]),
                    float(info["soft_spl"][e]),
                    float(info["distance_to_goal"][e]),
                    int(info["num_steps"][e]),
                    np.array(paths[e]) if record_paths else None,
                )
            paths[e] = [env.position[e].copy()]
            counted[e] = int(env.episode_index[e]) not in started
            started.add(int(env.episode_index[e]))
        if done.any():
            agent.reset(np.flatnonzero(done))
    ordered = [results[i] for i in range(len(eps))]
    if recorder is None:
        return ordered, None
    arrays = recorder.arrays([e.episode_id for e in eps])
    last = arrays["step_offset"][1:] - 1
    arrays |= episode_context(env, list(arrays["position"][last].astype(np.float64)))
    sim = env.config.sim
    arrays |= {
        "episode_id": np.array([e.episode_id for e in eps]),
        "scene_id": np.array([e.scene_id for e in eps]),
        "success": np.array([r.success for r in ordered], np.float32),
        "image_height": np.asarray(sim.height),
        "image_width": np.asarray(sim.width),
        "hfov": np.asarray(sim.hfov),
        "camera_height": np.asarray(sim.camera_height),
        "success_distance": np.asarray(env.config.task.success_distance),
        "max_episode_steps": np.asarray(env.config.task.max_episode_steps),
        "cell_size": np.asarray(CELL_SIZE),
    }
    return ordered, arrays


class RandomAgent:
    """Uniformly random actions (STOP included), a floor for every metric."""

    def __init__(self, seed: int = 0, num_actions: int = 6):
        self.rng = np.random.default_rng(seed)
        self.num_actions = num_actions

    def reset(self, envs: np.ndarray) -> None:
        """Nothing to forget."""

    def act(self, obs: dict, env: ObjectNavEnv) -> np.ndarray:
        """Random actions."""
        return self.rng.integers(0, self.num_actions, len(obs["gps"]))


class ForwardAgent:
    """Walks forward `steps` times, then calls STOP: the "walks forward and stops" baseline."""

    def __init__(self, steps: int = 10):
        self.steps = int(steps)
        self.count: np.ndarray | None = None

    def reset(self, envs: np.ndarray) -> None:
        """Restart the step counter of these envs."""
        if self.count is None:
            self.count = np.zeros(int(np.max(envs)) + 1, np.int64)
        self.count[envs] = 0

    def act(self, obs: dict, env: ObjectNavEnv) -> np.ndarray:
        """MOVE_FORWARD until the count, then STOP."""
        assert self.count is not None
        actions = np.where(self.count < self.steps, MOVE_FORWARD, STOP)
        self.count += 1
        return actions


class FrontierAgent:
    """The frontier-exploration expert as an agent (it sees what a policy sees, plus the
    semantic sensor and its elevation), in one of experts/frontier.FE_STYLES."""

    def __init__(self, style: str = "grid", seed: int = 0):
        self.style, self.seed = style, seed
        self.env = self._act = self._reset = None
        self._pending: list[np.ndarray] = []

    def reset(self, envs: np.ndarray) -> None:
        """Forget the maps of these envs."""
        if self._reset is None:
            self._pending.append(np.asarray(envs))  # before the first act: no expert yet
        else:
            self._reset(np.asarray(envs))

    def act(self, obs: dict, env: ObjectNavEnv) -> np.ndarray:
        """FE expert actions."""
        from pirlnav.experts.collect import make_expert

        if self.env is not env:
            self.env = env
            self._act, self._reset, _ = make_expert("fe", env, self.seed, self.style)
            self._reset(np.arange(env.num_envs))
            self._pending = []
        return self._act(obs)


class OracleAgent:
    """The shortest-path expert as an agent (privileged: it reads the true map)."""

    def __init__(self):
        self.expert = None

    def reset(self, envs: np.ndarray) -> None:
        """Nothing to forget."""

    def act(self, obs: dict, env: ObjectNavEnv) -> np.ndarray:
        """SP expert actions."""
        from pirlnav.experts.shortest_path import ShortestPathExpert

        if self.expert is None or self.expert.env is not env:
            self.expert = ShortestPathExpert(env)
        return self.expert.act()
