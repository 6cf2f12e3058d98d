"""Milliseconds per frame of an evaluation video (EpisodeFilm.add: map, path, pose, labels)
over one long episode, early and late, so a cost that grows with the path shows as a ratio.

    python bench/episode_film.py                 # a 500-step random walk in an S house
    python bench/episode_film.py --steps 1000 --json

A film draws only each step's new path segment: late frames cost about what early ones do.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from pirlnav.evaluate.video import EpisodeFilm  # noqa: E402
from pirlnav.sim.generate import generate_house  # noqa: E402
from pirlnav.sim.navmesh import build_navgrid  # noqa: E402


def main() -> None:
    """Print the timings (or one JSON object)."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--steps", type=int, default=500, help="frames of the episode")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args()
    house = generate_house("S", 3)
    film = EpisodeFilm(house, build_navgrid(house), "bench")
    walk = np.cumsum(np.random.default_rng(0).normal(0, 0.1, (args.steps, 3)), 0) * [1, 0, 1]
    rgb = np.zeros((64, 64, 3), np.uint8)
    times = []
    for i, p in enumerate(walk + house.origin + [3.0, 0.0, 3.0]):
        t = time.perf_counter()
        film.add(rgb, p, 0.1 * i)
        times.append(time.perf_counter() - t)
    tenth = max(1, args.steps // 10)
    early, late = 1e3 * np.median(times[1 : tenth + 1]), 1e3 * np.median(times[-tenth:])
    res = {
        "steps": args.steps,
        "seconds": float(sum(times)),
        "early_ms_per_frame": early,
        "late_ms_per_frame": late,
        "late_over_early": late / early,
    }
    if args.json:
        print(json.dumps(res))
    else:
        print(
            f"{args.steps} frames in {res['seconds']:.2f} s; median {early:.2f} ms per frame "
            f"over the first tenth, {late:.2f} ms over the last ({late / early:.2f}x)"
        )


if __name__ == "__main__":
    main()
