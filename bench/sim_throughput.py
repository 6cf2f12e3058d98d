"""Full ObjectNav env steps per second: motion, RGB-D-semantic render, sensors, measures.

    python bench/sim_throughput.py                       # 32 envs, 64x64, S houses
    python bench/sim_throughput.py --envs 1,8,32,128 --resolution 64,128,256 --houses M
    python bench/sim_throughput.py --json                # one JSON object

Actions are drawn at random: `--actions nav` (default) uses STOP 2%, MOVE_FORWARD 68%,
TURN_LEFT/RIGHT 15% each, like ObjectNav demonstrations, which rarely tilt the camera;
`--actions all` draws the six actions uniformly, so most cameras are tilted and take the
slower per-pixel renderer. Houses are generated into --data-dir/houses (cached).
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from pirlnav.config import EnvConfig, SimConfig  # noqa: E402
from pirlnav.sim.generate import load_or_generate  # noqa: E402
from pirlnav.task.dataset import dataset_from_houses  # noqa: E402
from pirlnav.task.env import ObjectNavEnv  # noqa: E402
from pirlnav.task.episodes import split_seeds  # noqa: E402

ACTION_MIX = {
    "nav": [0.02, 0.68, 0.15, 0.15, 0.0, 0.0],
    "all": [1 / 6] * 6,
}


def make_dataset(preset: str, num_houses: int, data_dir: Path):
    """Episodes in `num_houses` train houses of a preset (houses cached on disk)."""
    cache = data_dir / "houses"
    houses = (load_or_generate(cache, preset, s) for s in split_seeds("train", num_houses))
    dataset, houses = dataset_from_houses(houses)
    return dataset, houses


def measure(
    dataset, houses, envs: int, res: int, seconds: float, mix: str, repeats: int, seed: int = 0
):
    """Steps per second of one configuration (median of `repeats` windows), and where the
    time goes. This machine is noisy, so the best window is reported too."""
    cfg = EnvConfig(sim=SimConfig(height=res, width=res), num_envs=envs, seed=seed)
    env = ObjectNavEnv(dataset, houses, cfg)
    rng = np.random.default_rng(seed)
    p = ACTION_MIX[mix]
    render_time = [0.0]
    render = env.renderer.render

    def timed_render(*args, **kwargs):
        t0 = time.perf_counter()
        out = render(*args, **kwargs)
        render_time[0] += time.perf_counter() - t0
        return out

    env.renderer.render = timed_render
    env.reset()
    warm_end = time.perf_counter() + min(1.0, seconds / 3)
    while time.perf_counter() < warm_end:  # compile and warm caches
        env.step(rng.choice(6, size=envs, p=p))
    render_time[0] = 0.0
    steps = level = episodes = 0
    rates, wall = [], 0.0
    for _ in range(repeats):
        t0 = time.perf_counter()
        n = 0
        while time.perf_counter() - t0 < seconds / repeats:
            _, _, done, _ = env.step(rng.choice(6, size=envs, p=p))
            n += envs
            level += int(np.sum(env.pitch == 0.0))
            episodes += int(done.sum())
        dt = time.perf_counter() - t0
        rates.append(n / dt)
        steps += n
        wall += dt
    return {
        "envs": envs,
        "resolution": res,
        "steps_per_s": float(np.median(rates)),
        "steps_per_s_best": float(np.max(rates)),
        "render_fraction": render_time[0] / wall,
        "level_camera_fraction": level / max(steps, 1),
        "episodes_finished": episodes,
        "seconds": wall,
    }


def main() -> None:
    """Run the benchmark grid and print a table or one JSON object."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--resolution", default="64", help="comma-separated square sizes")
    ap.add_argument("--envs", default="32", help="comma-separated environment counts")
    ap.add_argument("--houses", default="S", help="house preset (S or M)")
    ap.add_argument("--num-houses", type=int, default=8, help="houses in the bank")
    ap.add_argument("--seconds", type=float, default=6.0, help="measured seconds per config")
    ap.add_argument("--repeats", type=int, default=3, help="windows per config (median reported)")
    ap.add_argument("--actions", choices=sorted(ACTION_MIX), default="nav")
    ap.add_argument("--data-dir", default="data", help="house cache root")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args()
    resolutions = [int(r) for r in args.resolution.split(",")]
    env_counts = [int(n) for n in args.envs.split(",")]
    t0 = time.perf_counter()
    dataset, houses = make_dataset(args.houses, args.num_houses, Path(args.data_dir))
    setup = time.perf_counter() - t0
    results = []
    for res in resolutions:
        for n in env_counts:
            r = measure(dataset, houses, n, res, args.seconds, args.actions, args.repeats)
            results.append(r)
            if not args.json:
                print(
                    f"{args.houses} houses  {res:4d}x{res:<4d} {n:4d} envs  "
                    f"{r['steps_per_s']:9.0f} steps/s (best {r['steps_per_s_best']:6.0f})  "
                    f"render {100 * r['render_fraction']:4.1f}%"
                    f"  level cameras {100 * r['level_camera_fraction']:5.1f}%",
                    flush=True,
                )
    meta = {
        "houses": args.houses,
        "num_houses": len(houses),
        "actions": args.actions,
        "setup_seconds": setup,
        "machine": platform.machine(),
        "cpus": __import__("os").cpu_count(),
    }
    if args.json:
        out = (
            dict(results[0])
            if len(results) == 1
            else {"results": results, "steps_per_s": results[-1]["steps_per_s"]}
        )
        print(json.dumps({**out, **meta}))


if __name__ == "__main__":
    main()
