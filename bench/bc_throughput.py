"""Behaviour-cloning samples per second: frames + forward + backward, and network only.

    python bench/bc_throughput.py                       # tiny preset, SP demos on S houses
    python bench/bc_throughput.py --preset small --json

`samples_per_s` times whole BC updates as BC runs them (frames read from the demos' frame
cache, `learn/demo_frames.py`, then the gradient steps); `replay_samples_per_s` the same
updates with every frame rendered by replaying the demos (the path before the cache, and BC's
with --no-frame-cache); `network_only_samples_per_s` the same updates on one ready-made
rollout, so the differences are what getting the frames costs. `cache_build_s` is the one-off
rendering of the cache. Medians over three rounds of --updates timed updates per way, after
two warm-up updates each (this machine is noisy; each way runs its updates back to back, as a
BC run does: interleaving them update by update evicted each other's caches and cost the
cached way about a quarter).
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
from pirlnav.learn.bc import BCTrainer, bc_frame_cache  # noqa: E402
from pirlnav.learn.configs import BCConfig  # noqa: E402
from pirlnav.task.env import load_houses  # noqa: E402


def main() -> None:
    """Time BC updates and print a line or one JSON object."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--preset", default="tiny")
    ap.add_argument("--envs", type=int, default=16)
    ap.add_argument("--updates", type=int, default=5)
    ap.add_argument("--demos", type=int, default=200, help="SP demos to replay (made if missing)")
    ap.add_argument("--data-dir", default="data")
    ap.add_argument(
        "--semantic-aux",
        type=float,
        default=0.0,
        help="weight of BC's auxiliary semantic loss (0: off, the paper's BC)",
    )
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(2)
    folder = collect_demos("sp", "train", "S", args.demos, args.data_dir, progress=False)
    demos = load_demos(folder)
    houses = load_houses(demos.episodes, Path(args.data_dir) / "houses")
    cfg = BCConfig(
        policy_preset=args.preset,
        num_envs=args.envs,
        total_steps=10**9,
        semantic_aux=args.semantic_aux,
    )
    root = Path(args.data_dir) / "frames"
    t0 = time.perf_counter()
    frames = bc_frame_cache(cfg, demos, houses, root)
    build_s = time.perf_counter() - t0  # 0 when the cache was made by an earlier run
    if frames is None:
        sys.exit("bc_throughput: no room on the disk for the frame cache")
    cached, replayed = BCTrainer(cfg, demos, houses, frames=frames), BCTrainer(cfg, demos, houses)
    for tr in (cached, replayed):
        for _ in range(2):
            tr.learn(tr.collect())
    # Blocks of --updates updates per way, in three rounds: one way's updates run back to back
    # (as in a BC run), and the rounds spread the machine's drift over all three ways.
    full, replay, collect, net = [], [], [], []
    for _ in range(3):
        for _ in range(args.updates):
            t0 = time.perf_counter()
            batch = cached.collect()
            t1 = time.perf_counter()
            cached.learn(batch)
            full.append(time.perf_counter() - t0)
            collect.append(t1 - t0)
        for _ in range(args.updates):
            t0 = time.perf_counter()
            replayed.learn(replayed.collect())
            replay.append(time.perf_counter() - t0)
        for _ in range(args.updates):
            t0 = time.perf_counter()
            cached.learn(batch)
            net.append(time.perf_counter() - t0)
    n = cached.steps_per_update
    out = {
        "preset": args.preset,
        "resolution": cached.policy_cfg.image_size,
        "envs": args.envs,
        "semantic_aux": args.semantic_aux,
        "samples_per_update": n,
        "samples_per_s": n / float(np.median(full)),
        "replay_samples_per_s": n / float(np.median(replay)),
        "network_only_samples_per_s": n / float(np.median(net)),
        "frames_fraction": float(np.median(collect) / np.median(full)),
        "cache_frames": int(demos.offsets[-1]),
        "cache_bytes": frames.nbytes,
        "cache_build_s": build_s,
        "parameters": sum(p.numel() for p in cached.policy.parameters()),
    }
    if args.json:
        print(json.dumps(out))
    else:
        print(
            f"{args.preset} ({out['resolution']}px, {out['parameters'] / 1e6:.2f}M params): "
            f"{out['samples_per_s']:.0f} samples/s end to end from the frame cache "
            f"({100 * out['frames_fraction']:.0f}% of an update reading frames), "
            f"{out['replay_samples_per_s']:.0f} replaying, "
            f"{out['network_only_samples_per_s']:.0f} network only; cache "
            f"{out['cache_bytes'] / 2**20:.0f} MiB for {out['cache_frames']:,} frames, "
            f"built in {out['cache_build_s']:.1f} s"
        )


if __name__ == "__main__":
    main()
