"""PPO env steps per second end to end (rollout + update), with 1 or N DD-PPO workers.

    python bench/ppo_throughput.py                          # tiny preset, pirlnav recipe, 1 worker
    python bench/ppo_throughput.py --workers 2 --json
    python bench/ppo_throughput.py --recipe scratch         # PPO from scratch: encoder trains

`steps_per_s` is env steps of all workers over the wall time of --updates timed updates (after
two warm-up updates). The finetune recipes are timed in their phase 2 (actor, GRU and critic all
training; phase 1 is cheaper). The split shows where the time goes: the simulator (env.step),
acting (policy inference while collecting) and learning (PPO epochs).

The starting weights are the preset's random init saved as a "BC" checkpoint, or `--init`, a
real BC checkpoint. They matter for the simulator's share: a random policy takes LOOK_UP and
LOOK_DOWN a third of the time, so about half its cameras are tilted and take the per-pixel
renderer (about 6x a level camera's cost at 64x64), while a BC policy from FE demos almost
never tilts. `level_camera_fraction` says which case a number is.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from pirlnav.cli import main as cli  # noqa: E402
from pirlnav.layout import episodes_dir, load_checkpoint, save_atomic  # noqa: E402
from pirlnav.learn.configs import PPOConfig  # noqa: E402
from pirlnav.learn.distributed import spawn_local, train_worker  # noqa: E402
from pirlnav.learn.ppo import PPOTrainer  # noqa: E402
from pirlnav.policy.config import preset  # noqa: E402
from pirlnav.policy.net import ObjectNavPolicy  # noqa: E402
from pirlnav.task.dataset import read_dataset  # noqa: E402
from pirlnav.task.env import load_houses  # noqa: E402


def main() -> None:
    """Time PPO updates and print a line or one JSON object."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--preset", default="tiny", help="policy preset (tiny, small, paper)")
    ap.add_argument("--recipe", default="pirlnav", help="finetune recipe, or scratch")
    ap.add_argument("--workers", type=int, default=1, help="DD-PPO workers (local gloo group)")
    ap.add_argument("--envs", type=int, default=16, help="environments per worker")
    ap.add_argument("--updates", type=int, default=5, help="timed updates")
    ap.add_argument(
        "--init",
        default=None,
        help="BC checkpoint (.pt or run folder) to start from (default: "
        "the preset's random init, whose random LOOK actions tilt half the cameras)",
    )
    ap.add_argument("--data-dir", default="data")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    folder = episodes_dir(args.data_dir, "S", "train")
    if not folder.exists():
        cli(["episodes", "--data-dir", args.data_dir, "--split", "train", "--houses", "20"])
    if args.init:
        from pirlnav.layout import checkpoint_file
        from pirlnav.policy.net import policy_from_state

        policy = policy_from_state(load_checkpoint(checkpoint_file(args.init)))
    else:
        policy = ObjectNavPolicy(preset(args.preset))
    cfg = PPOConfig(
        recipe=args.recipe,
        policy_preset=args.preset,
        num_envs=args.envs,
        total_steps=10**9,
        critic_until=0.0,
        warmup_until=0.0,
    )
    with tempfile.TemporaryDirectory() as tmp:
        init = Path(tmp) / "init.pt"
        save_atomic({"policy": policy.state_dict(), "policy_config": asdict(policy.cfg)}, init)
        if args.workers == 1:
            torch.set_num_threads(2)

            dataset = read_dataset(folder)
            tr = PPOTrainer(
                cfg,
                dataset,
                load_houses(dataset, Path(args.data_dir) / "houses"),
                load_checkpoint(init) if cfg.recipe != "scratch" else None,
            )
            for _ in range(2):
                tr.train_update()
            env, counts = tr.collector.env, {"level": 0, "cameras": 0}
            step = env.step

            def counted_step(actions):
                counts["level"] += int(np.sum(env.pitch == 0.0))
                counts["cameras"] += len(actions)
                return step(actions)

            env.step = counted_step
            t0 = time.perf_counter()
            metrics = [tr.train_update() for _ in range(args.updates)]
            seconds = time.perf_counter() - t0
            steps = sum(m["update_steps"] for m in metrics)
        else:
            spec = {
                "cfg": asdict(cfg),
                "episodes": str(folder),
                "houses": str(Path(args.data_dir) / "houses"),
                "init": str(init) if cfg.recipe != "scratch" else None,
                "updates": args.updates + 2,
                "out": tmp,
            }
            spawn_local(args.workers, train_worker, spec)
            ranks = [
                torch.load(Path(tmp) / f"rank-{r}.pt", weights_only=False)
                for r in range(args.workers)
            ]
            metrics = ranks[0]["metrics"][2:]  # drop the warm-up updates
            seconds = sum(m["rollout_s"] + m["learn_s"] for m in metrics)
            steps = sum(m["update_steps"] for m in metrics)
    parts = {k: float(np.sum([m[k] for m in metrics])) for k in ("env_s", "rollout_s", "learn_s")}
    total = parts["rollout_s"] + parts["learn_s"]
    out = {
        "preset": args.preset,
        "recipe": args.recipe,
        "resolution": policy.cfg.image_size,
        "workers": args.workers,
        "envs_per_worker": args.envs,
        "steps_per_s": steps / seconds,
        "sim_fraction": parts["env_s"] / total,
        "acting_fraction": (parts["rollout_s"] - parts["env_s"]) / total,
        "learning_fraction": parts["learn_s"] / total,
        "parameters": sum(p.numel() for p in policy.parameters()),
        "init": args.init or "random",
    }
    if args.workers == 1:
        out["level_camera_fraction"] = counts["level"] / max(counts["cameras"], 1)
    if args.json:
        print(json.dumps(out))
    else:
        print(
            f"{args.preset} {args.recipe} x{args.workers} worker(s): {out['steps_per_s']:.0f} "
            f"env steps/s end to end (sim {100 * out['sim_fraction']:.0f}%, acting "
            f"{100 * out['acting_fraction']:.0f}%, learning "
            f"{100 * out['learning_fraction']:.0f}%)"
            + (
                f", level cameras {100 * out['level_camera_fraction']:.0f}%"
                if "level_camera_fraction" in out
                else ""
            )
        )


if __name__ == "__main__":
    main()
