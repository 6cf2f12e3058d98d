"""Teleop page latency: key press to the new frame drawn, measured in the browser.

    python bench/teleop_latency.py                        # 256x256, 120 presses
    python bench/teleop_latency.py --presses 60 --screenshot docs/images/teleop.png

Serves `pirlnav teleop` in-process on loopback, opens the page in headless Chromium
(selenium, Debian's chromium and chromedriver), walks the SP expert's path of the first
episode minus its STOP (the screenshot is taken there, the goal in view), then presses a
cycle of keys, one at a time, each after the previous frame is drawn. The page times each
press from `performance.now()` in its keydown handler to the animation frame after the new
image is drawn on the canvas (teleop.js); `server_ms` is the server's share (step, render,
PNG, journal fsync). Nothing is recorded: the demos go to a temporary folder.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from pirlnav.config import SimConfig  # noqa: E402
from pirlnav.experts.collect import run_expert  # noqa: E402
from pirlnav.sim.agent import ACTION_NAMES  # noqa: E402
from pirlnav.sim.generate import load_or_generate  # noqa: E402
from pirlnav.task.dataset import EpisodeDataset, dataset_from_houses  # noqa: E402
from pirlnav.task.episodes import split_seeds  # noqa: E402
from pirlnav.teleop.driver import chrome, open_page, press_actions  # noqa: E402
from pirlnav.teleop.server import serve_in_thread  # noqa: E402
from pirlnav.teleop.sessions import Teleop  # noqa: E402

CYCLE = [
    "TURN_LEFT",
    "MOVE_FORWARD",
    "TURN_RIGHT",
    "LOOK_DOWN",
    "LOOK_UP",
    "TURN_RIGHT",
    "MOVE_FORWARD",
    "TURN_LEFT",
]
"""Level views except the one after LOOK_DOWN (and after LOOK_UP from level, never here)."""


def stats(ms: list[float]) -> dict:
    a = np.asarray(ms)
    return {
        "n": len(a),
        "median_ms": round(float(np.median(a)), 1),
        "p95_ms": round(float(np.percentile(a, 95)), 1),
        "max_ms": round(float(a.max()), 1),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resolution", type=int, default=256)
    ap.add_argument("--presses", type=int, default=120, help="timed presses (>= 50)")
    ap.add_argument("--data-dir", default="data", help="houses are cached in DATA/houses")
    ap.add_argument("--screenshot", default=None, help="PNG of the page near the goal")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args()
    houses = [
        load_or_generate(Path(args.data_dir) / "houses", "S", s) for s in split_seeds("train", 1)
    ]
    dataset, houses = dataset_from_houses(houses, 6)
    demos = run_expert("sp", dataset, houses, SimConfig(height=8, width=8), num_envs=6)
    first = next(i for i, d in enumerate(demos) if d.success and len(d.actions) > 12)
    order = [first] + [i for i in range(len(demos)) if i != first]
    dataset = EpisodeDataset([dataset.episodes[i] for i in order], dataset.goals_by_category)
    approach = [ACTION_NAMES[a] for a in demos[first].actions[:-1]]
    with tempfile.TemporaryDirectory() as tmp:
        teleop = Teleop(dataset, Path(args.data_dir) / "houses", tmp, "train", args.resolution)
        teleop.warm_up()
        driver = chrome()
        try:
            with serve_in_thread(teleop) as url:
                open_page(driver, url + "/")
                press_actions(driver, approach)
                if args.screenshot:
                    Path(args.screenshot).parent.mkdir(parents=True, exist_ok=True)
                    driver.save_screenshot(args.screenshot)
                cycle = (CYCLE * (args.presses // len(CYCLE) + 1))[: args.presses]
                lat = press_actions(driver, cycle)
        finally:
            driver.quit()
            teleop.close()
    by = {k: stats([x["ms"] for x in lat if x["action"] == k]) for k in dict.fromkeys(cycle)}
    out = {
        "resolution": args.resolution,
        "presses": stats([x["ms"] for x in lat]),
        "server": stats([x["server_ms"] for x in lat]),
        "by_action": by,
        "machine": f"{platform.machine()}, {platform.python_version()}",
    }
    if args.json:
        print(json.dumps(out))
        return
    p, s = out["presses"], out["server"]
    print(
        f"teleop {args.resolution}x{args.resolution}: {p['n']} presses, key press -> frame "
        f"drawn median {p['median_ms']} ms, p95 {p['p95_ms']} ms, max {p['max_ms']} ms "
        f"(server share median {s['median_ms']} ms, p95 {s['p95_ms']} ms)"
    )
    for k, v in by.items():
        print(f"  {k:<13} n={v['n']:>3}  median {v['median_ms']:>6} ms  p95 {v['p95_ms']:>6} ms")


if __name__ == "__main__":
    main()
