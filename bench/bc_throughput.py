"""Behaviour-cloning samples per second: demo replay + forward + backward, and network only.

    python bench/bc_throughput.py                       # tiny preset, SP demos on S houses
    python bench/bc_throughput.py --preset small --json

`samples_per_s` times whole BC updates (replaying demos through the simulator with rendering,
then the gradient steps); `network_only_samples_per_s` times the same updates on one
ready-made rollout, so the difference is what everything but the network costs. Medians of
--updates timed updates after two warm-up updates (this machine is noisy).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from pirlnav.experts.collect import collect_demos  # noqa: E402
from pirlnav.experts.demos import load_demos  # noqa: E402
from pirlnav.learn.bc import BCConfig, BCTrainer  # noqa: E402
from pirlnav.task.env import load_houses  # noqa: E402


def main() -> None:
    """Time BC updates and print a line or one JSON object."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--preset", default="tiny")
    ap.add_argument("--envs", type=int, default=16)
    ap.add_argument("--updates", type=int, default=5)
    ap.add_argument("--demos", type=int, default=200, help="SP demos to replay (made if missing)")
    ap.add_argument("--data-dir", default="data")
    ap.add_argument("--semantic-aux", type=float, default=0.0,
                    help="weight of BC's auxiliary semantic loss (0: off, the paper's BC)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(2)
    folder = collect_demos("sp", "train", "S", args.demos, args.data_dir, progress=False)
    demos = load_demos(folder)
    houses = load_houses(demos.episodes, Path(args.data_dir) / "houses")
    cfg = BCConfig(preset=args.preset, num_envs=args.envs, total_steps=10**9,
                   semantic_aux=args.semantic_aux)  # fmt: skip
    tr = BCTrainer(cfg, demos, houses)
    for _ in range(2):
        tr.learn(tr.collect())
    full, replay, net = [], [], []
    for _ in range(args.updates):
        t0 = time.perf_counter()
        batch = tr.collect()
        t1 = time.perf_counter()
        tr.learn(batch)
        t2 = time.perf_counter()
        full.append(t2 - t0)
        replay.append(t1 - t0)
    for _ in range(args.updates):
        t0 = time.perf_counter()
        tr.learn(batch)
        net.append(time.perf_counter() - t0)
    n = tr.steps_per_update
    out = {
        "preset": args.preset,
        "resolution": tr.policy_cfg.image_size,
        "envs": args.envs,
        "semantic_aux": args.semantic_aux,
        "samples_per_update": n,
        "samples_per_s": n / float(np.median(full)),
        "network_only_samples_per_s": n / float(np.median(net)),
        "replay_fraction": float(np.median(replay) / np.median(full)),
        "parameters": sum(p.numel() for p in tr.policy.parameters()),
    }
    if args.json:
        print(json.dumps(out))
    else:
        print(f"{args.preset} ({out['resolution']}px, {out['parameters'] / 1e6:.2f}M params): "
              f"{out['samples_per_s']:.0f} samples/s end to end, "
              f"{out['network_only_samples_per_s']:.0f} network only, replay "
              f"{100 * out['replay_fraction']:.0f}% of an update")  # fmt: skip


if __name__ == "__main__":
    main()
