"""Demonstration steps generated per second, and the expert's success rate.

    python bench/demo_throughput.py --source sp --houses S
    python bench/demo_throughput.py --source fe --houses M --json

Runs the expert on every episode of a few val houses (episodes as `pirlnav demos` samples
them), batched over --envs environments, rendering only when the expert needs observations.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from pirlnav.config import SimConfig  # noqa: E402
from pirlnav.experts.collect import run_expert  # noqa: E402
from pirlnav.sim.generate import load_or_generate  # noqa: E402
from pirlnav.task.dataset import EpisodeDataset, dataset_from_houses  # noqa: E402
from pirlnav.task.episodes import split_seeds  # noqa: E402


def main() -> None:
    """Time the expert over the episodes and print a line or one JSON object."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--source", choices=["sp", "fe"], default="sp")
    ap.add_argument("--houses", default="S", help="house preset")
    ap.add_argument("--num-houses", type=int, default=6)
    ap.add_argument("--per-house", type=int, default=10)
    ap.add_argument("--envs", type=int, default=32)
    ap.add_argument("--resolution", type=int, default=64)
    ap.add_argument("--data-dir", default="data", help="house cache root")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    sim = SimConfig(height=args.resolution, width=args.resolution)
    cache = Path(args.data_dir) / "houses"
    houses = (load_or_generate(cache, args.houses, s) for s in split_seeds("val", args.num_houses))
    dataset, houses = dataset_from_houses(houses, args.per_house)
    run_expert(
        args.source, EpisodeDataset(dataset.episodes[:2], dataset.goals_by_category), houses, sim, 2
    )  # compile
    t0 = time.perf_counter()
    demos = run_expert(args.source, dataset, houses, sim, args.envs)
    wall = time.perf_counter() - t0
    steps = sum(len(d.actions) for d in demos)
    d0 = np.array([d.episode.geodesic_distance for d in demos])
    walked = np.array([np.sum(np.linalg.norm(np.diff(d.positions, axis=0), axis=1)) for d in demos])
    ok = np.array([d.success for d in demos])
    out = {
        "source": args.source,
        "houses": args.houses,
        "episodes": len(demos),
        "steps_per_s": steps / wall,
        "success_rate": float(ok.mean()),
        "mean_steps": steps / len(demos),
        "path_over_d0": float(np.mean(walked[ok] / d0[ok])) if ok.any() else None,
        "envs": args.envs,
        "resolution": args.resolution,
        "seconds": wall,
    }
    if args.json:
        print(json.dumps(out))
    else:
        print(
            f"{args.source} on {len(demos)} {args.houses} episodes: {out['steps_per_s']:.0f} demo "
            f"steps/s, success {100 * out['success_rate']:.1f}%, {out['mean_steps']:.1f} steps "
            f"per demo, path / d0 {out['path_over_d0']:.2f}"
        )


if __name__ == "__main__":
    main()
