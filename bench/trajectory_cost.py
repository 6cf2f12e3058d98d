"""Extra cost of recording per-step trajectories in an evaluation (issue 11).

    python bench/trajectory_cost.py                      # 64 episodes, 16 envs, 64x64, S val
    python bench/trajectory_cost.py --agent policy       # a (random-weight) tiny policy

Runs the same episodes with `evaluate` (no recording) and `evaluate_with_trajectories`,
alternating, `--repeats` times each, and prints the median wall time of each, the
difference per env step, and the size of the compressed trajectories.npz per episode.
The random walker is the worst case for the relative cost (acting is free); a policy agent
is what `pirlnav eval` of a checkpoint runs.
"""

from __future__ import annotations

import argparse
import io
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from pirlnav.config import EnvConfig, SimConfig  # noqa: E402
from pirlnav.evaluate.evaluator import (  # noqa: E402
    RandomAgent,
    evaluate,
    evaluate_with_trajectories,
)
from pirlnav.sim.generate import load_or_generate  # noqa: E402
from pirlnav.task.dataset import dataset_from_houses  # noqa: E402
from pirlnav.task.episodes import split_seeds  # noqa: E402


class WalkerAgent(RandomAgent):
    """Random actions in the mix of ObjectNav demonstrations (STOP 1%, MOVE_FORWARD 68%,
    turns 31%; level cameras), so episodes run long as a trained policy's do."""

    def act(self, obs, env):
        """Random navigation actions."""
        return self.rng.choice(4, size=len(obs["gps"]), p=[0.01, 0.68, 0.155, 0.155])


def make_agent(name: str):
    """The walker or a tiny policy with random weights (argmax actions)."""
    if name == "random":
        return WalkerAgent(0)
    import torch

    from pirlnav.evaluate.policy_agent import PolicyAgent
    from pirlnav.policy.config import preset
    from pirlnav.policy.net import ObjectNavPolicy

    return PolicyAgent(ObjectNavPolicy(preset("tiny"), torch.Generator().manual_seed(0)))


def time_recorder() -> dict[str, float]:
    """Wrap the recorder's methods and the per-episode context to sum their wall time (the
    part of the difference that is the recorder's, whatever the machine's load)."""
    from pirlnav.evaluate import trajectory

    spent: dict[str, float] = {}

    def timed(owner, name):
        fn = getattr(owner, name)
        spent[name] = 0.0

        def wrapper(*a, **k):
            t = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                spent[name] += time.perf_counter() - t

        setattr(owner, name, wrapper)

    for name in ("before", "after", "arrays"):
        timed(trajectory.TrajectoryRecorder, name)
    timed(trajectory, "episode_context")
    return spent


def main() -> None:
    """Time both evaluation paths and print the comparison."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=64)
    ap.add_argument("--envs", type=int, default=16)
    ap.add_argument("--resolution", type=int, default=64)
    ap.add_argument("--houses", type=int, default=4)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--agent", default="random", choices=["random", "policy"])
    ap.add_argument("--data-dir", default="data")
    args = ap.parse_args()
    cache = Path(args.data_dir) / "houses"
    houses = [load_or_generate(cache, "S", s) for s in split_seeds("val", args.houses)]
    dataset, houses = dataset_from_houses(houses, -(-args.episodes // args.houses))
    cfg = EnvConfig(
        sim=SimConfig(height=args.resolution, width=args.resolution), num_envs=args.envs
    )
    spent = time_recorder()
    times = {"plain": [], "recorded": []}
    steps, arrays = 0, None
    for _ in range(args.repeats):
        t = time.perf_counter()
        res = evaluate(make_agent(args.agent), dataset, houses, cfg, args.episodes)
        times["plain"].append(time.perf_counter() - t)
        t = time.perf_counter()
        _, arrays = evaluate_with_trajectories(
            make_agent(args.agent), dataset, houses, cfg, args.episodes
        )
        times["recorded"].append(time.perf_counter() - t)
        steps = sum(r.num_steps for r in res)
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    plain, rec = (float(np.median(v)) for v in times.values())
    print(
        f"{args.agent} agent, {args.episodes} episodes ({steps} env steps), {args.envs} envs, "
        f"{args.resolution}x{args.resolution}, median of {args.repeats}:"
    )
    print(f"  evaluate                   {plain:7.2f} s  ({steps / plain:,.0f} steps/s)")
    print(f"  evaluate_with_trajectories {rec:7.2f} s  ({steps / rec:,.0f} steps/s)")
    inside = sum(spent.values()) / args.repeats
    print(
        f"  time inside the recorder   {inside:7.2f} s  ({1e6 * inside / steps:.1f} us per env "
        f"step, {100 * inside / plain:.1f}% of the plain run; "
        + ", ".join(f"{k} {v / args.repeats:.2f} s" for k, v in spent.items())
        + ")"
    )
    print(
        f"  extra {100 * (rec / plain - 1):+.1f}%, {1e6 * (rec - plain) / steps:+.1f} us per "
        f"env step; trajectories.npz {buf.tell() / 1024:.0f} KiB "
        f"({buf.tell() / args.episodes / 1024:.1f} KiB per episode, "
        f"{buf.tell() / steps:.0f} bytes per step)"
    )


if __name__ == "__main__":
    main()
