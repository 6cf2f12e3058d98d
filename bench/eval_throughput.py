"""Evaluation time of a policy on a benchmark split: seconds per 1,000 episodes.

    python bench/eval_throughput.py --episodes 200                      # a random tiny policy
    python bench/eval_throughput.py --checkpoint data/runs/quickstart/pirlnav --episodes 1000
    python bench/eval_throughput.py --episodes 200 --envs 16,32 --json

`pirlnav eval`'s loop (evaluate.run.run_evaluation: trajectories recorded, results written) on
the first --episodes of benchmark v2's S val split (made into --data-dir when missing), actions
sampled. A random-init policy calls STOP within a few steps, so it only times the fixed costs
(houses, env, files); a trained checkpoint (--checkpoint) gives the time users see.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from dataclasses import asdict
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from pirlnav import api  # noqa: E402
from pirlnav.layout import save_atomic  # noqa: E402
from pirlnav.policy.config import preset  # noqa: E402
from pirlnav.policy.net import ObjectNavPolicy  # noqa: E402


def main() -> None:
    """Time evaluations and print lines or one JSON object."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument(
        "--checkpoint", default=None, help="a run folder or .pt (default: a random tiny policy)"
    )
    ap.add_argument("--episodes", type=int, default=200, help="episodes evaluated")
    ap.add_argument("--envs", default="16", help="comma-separated env counts")
    ap.add_argument("--preset", default="S", help="house preset of the val split")
    ap.add_argument("--data-dir", default="data")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(2)
    folder = api.episodes_or_default(
        None, data_dir=args.data_dir, house_preset=args.preset, split="val"
    )
    with tempfile.TemporaryDirectory() as tmp:
        target = args.checkpoint
        if target is None:
            policy = ObjectNavPolicy(preset("tiny"), torch.Generator().manual_seed(0))
            target = str(Path(tmp) / "random.pt")
            save_atomic(
                {"policy": policy.state_dict(), "policy_config": asdict(policy.cfg)}, target
            )
        rows = []
        for envs in (int(e) for e in args.envs.split(",")):
            t0 = time.perf_counter()
            r = api.evaluate(
                target,
                episodes=folder,
                num_episodes=args.episodes,
                envs=envs,
                sample=True,
                out=Path(tmp) / f"eval-{envs}",
                data_dir=args.data_dir,
            )
            seconds = time.perf_counter() - t0
            steps = sum(
                e["num_steps"]
                for e in json.loads((r.path / "results.json").read_text())["episodes_detail"]
            )
            rows.append(
                {
                    "envs": envs,
                    "episodes": args.episodes,
                    "seconds": seconds,
                    "seconds_per_1000": 1000 * seconds / args.episodes,
                    "env_steps_per_s": steps / seconds,
                    "mean_steps": steps / args.episodes,
                    "success": r.success,
                }
            )
    if args.json:
        print(json.dumps({"target": args.checkpoint or "random tiny", "rows": rows}, indent=1))
        return
    for r in rows:
        print(
            f"{args.checkpoint or 'random tiny policy'}, {r['envs']} envs: {r['episodes']} "
            f"episodes ({r['mean_steps']:.0f} steps each) in {r['seconds']:.1f} s = "
            f"{r['seconds_per_1000']:.0f} s per 1,000 ({r['env_steps_per_s']:.0f} env steps/s, "
            f"success {100 * r['success']:.1f}%)"
        )


if __name__ == "__main__":
    main()
