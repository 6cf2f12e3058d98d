"""BC samples/s and PPO env steps/s per policy preset on one device (a GPU by default).

    python bench/gpu_throughput.py                                  # tiny, small, paper on CUDA
    python bench/gpu_throughput.py --presets paper --amp --json     # bf16 autocast
    python bench/gpu_throughput.py --device cpu --presets tiny      # the CPU, for comparison

Both use the real trainers: `BCTrainer` on shortest-path demos of S houses (made under
--data-dir if missing, as bench/bc_throughput.py does) and `PPOTrainer` with the pirlnav
recipe in its phase 2 (actor, GRU and critic training; the encoder frozen), from the preset's
random init saved as a "BC" checkpoint, as bench/ppo_throughput.py does. The simulator always
renders on the CPU; the policy, its updates and (for BC) the rollouts' copies live on the
device. `samples_per_s` / `steps_per_s` time whole updates (replay or rollout, then learning);
BC's `network_only_samples_per_s` repeats the updates on one ready-made rollout. Each is timed
over at least --seconds (and one update) after two warm-up updates, the device synchronised
before the clock stops.

Without a CUDA device, `--device auto`, `cuda` or `cuda:N` prints one line saying so and exits 0.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import tempfile
import time
from dataclasses import asdict
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from pirlnav.devices import resolve_device  # noqa: E402
from pirlnav.layout import episodes_dir  # noqa: E402

PRESETS = ("tiny", "small", "paper")


def synchronize(device: torch.device) -> None:
    """Wait for the device's queued work (CUDA kernels run asynchronously)."""
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def timed(step, device: torch.device, seconds: float) -> tuple[int, float]:
    """Call `step()` until `seconds` have passed (at least once): (calls, wall seconds)."""
    synchronize(device)
    t0 = time.perf_counter()
    calls = 0
    while calls == 0 or time.perf_counter() - t0 < seconds:
        step()
        calls += 1
    synchronize(device)
    return calls, time.perf_counter() - t0


def bc_throughput(
    preset: str, device: torch.device, amp: bool, envs: int, seconds: float, demos, houses
) -> dict:
    """BC samples/s end to end and network only, with `envs` envs x 64 steps per update."""
    from pirlnav.learn.bc import BCTrainer
    from pirlnav.learn.configs import BCConfig

    cfg = BCConfig(
        policy_preset=preset, num_envs=envs, total_steps=10**9, device=str(device), amp=amp
    )
    tr = BCTrainer(cfg, demos, houses)
    for _ in range(2):
        tr.learn(tr.collect())
    updates, wall = timed(lambda: tr.learn(tr.collect()), device, seconds)
    batch = tr.collect()
    net_updates, net_wall = timed(lambda: tr.learn(batch), device, seconds)
    n = tr.steps_per_update
    return {
        "samples_per_update": n,
        "samples_per_s": n * updates / wall,
        "network_only_samples_per_s": n * net_updates / net_wall,
        "timed_updates": updates,
        "parameters": sum(p.numel() for p in tr.policy.parameters()),
    }


def ppo_throughput(
    preset: str, device: torch.device, amp: bool, envs: int, seconds: float, dataset, houses
) -> dict:
    """PPO env steps/s end to end (rollout + 2 epochs x 2 minibatches), pirlnav recipe phase 2."""
    from pirlnav.layout import load_checkpoint, save_atomic
    from pirlnav.learn.configs import PPOConfig
    from pirlnav.learn.ppo import PPOTrainer
    from pirlnav.policy.config import preset as policy_preset
    from pirlnav.policy.net import ObjectNavPolicy

    kw = dict(
        recipe="pirlnav",
        policy_preset=preset,
        num_envs=envs,
        total_steps=10**9,
        critic_until=0.0,
        warmup_until=0.0,
    )
    kw.update(device=str(device), amp=amp)
    policy = ObjectNavPolicy(policy_preset(preset))
    with tempfile.TemporaryDirectory() as tmp:
        init = Path(tmp) / "init.pt"
        save_atomic({"policy": policy.state_dict(), "policy_config": asdict(policy.cfg)}, init)
        tr = PPOTrainer(PPOConfig(**kw), dataset, houses, load_checkpoint(init))
    for _ in range(2):
        tr.train_update()
    metrics: list[dict] = []
    updates, wall = timed(lambda: metrics.append(tr.train_update()), device, seconds)
    steps = sum(m["update_steps"] for m in metrics)
    return {
        "steps_per_update": steps // updates,
        "steps_per_s": steps / wall,
        "timed_updates": updates,
    }


def main() -> None:
    """Measure the presets and print a line each, or one JSON object."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--device", default="auto", help="auto (CUDA), cpu, cuda or cuda:N")
    ap.add_argument("--presets", default=",".join(PRESETS), help="comma-separated policy presets")
    ap.add_argument("--seconds", type=float, default=10.0, help="timed seconds per measurement")
    ap.add_argument("--envs", type=int, default=16, help="environments (BC and PPO)")
    ap.add_argument("--amp", action="store_true", help="bf16 autocast (CUDA only)")
    ap.add_argument("--demos", type=int, default=100, help="SP demos to replay (made if missing)")
    ap.add_argument("--skip", default="", help="bc or ppo: leave that part out")
    ap.add_argument("--data-dir", default="data")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    wants_cuda = args.device.strip().lower() == "auto" or args.device.lower().startswith("cuda")
    if wants_cuda and not torch.cuda.is_available():
        print(
            "gpu_throughput: no CUDA device is available on this machine; nothing measured "
            "(--device cpu measures the CPU)"
        )
        return
    try:
        device = resolve_device(args.device)
    except ValueError as e:
        ap.error(str(e))
    presets = [p.strip() for p in args.presets.split(",") if p.strip()]
    unknown = [p for p in presets if p not in PRESETS]
    if unknown:
        ap.error(f"unknown preset {unknown[0]!r}; known: {', '.join(PRESETS)}")

    from pirlnav.cli import main as cli
    from pirlnav.experts.collect import collect_demos
    from pirlnav.experts.demos import load_demos
    from pirlnav.task.dataset import read_dataset
    from pirlnav.task.env import load_houses

    houses_dir = Path(args.data_dir) / "houses"
    results = []
    for preset in presets:
        row: dict = {"preset": preset}
        if args.skip != "bc":
            folder = collect_demos("sp", "train", "S", args.demos, args.data_dir, progress=False)
            demos = load_demos(folder)
            row["bc"] = bc_throughput(
                preset,
                device,
                args.amp,
                args.envs,
                args.seconds,
                demos,
                load_houses(demos.episodes, houses_dir),
            )
        if args.skip != "ppo":
            episodes = episodes_dir(args.data_dir, "S", "train")
            if not episodes.exists():
                with contextlib.redirect_stdout(sys.stderr):  # keep stdout one JSON object
                    cli(
                        [
                            "episodes",
                            "--data-dir",
                            args.data_dir,
                            "--split",
                            "train",
                            "--houses",
                            "20",
                        ]
                    )
            dataset = read_dataset(episodes)
            row["ppo"] = ppo_throughput(
                preset,
                device,
                args.amp,
                args.envs,
                args.seconds,
                dataset,
                load_houses(dataset, houses_dir),
            )
        results.append(row)
        if not args.json:
            print(summary_line(row, device, args.amp), flush=True)
    if args.json:
        name = torch.cuda.get_device_name(device) if device.type == "cuda" else "cpu"
        print(
            json.dumps(
                {
                    "device": str(device),
                    "device_name": name,
                    "amp": args.amp,
                    "envs": args.envs,
                    "torch_threads": torch.get_num_threads(),
                    "results": results,
                }
            )
        )


def summary_line(row: dict, device: torch.device, amp: bool) -> str:
    """One human-readable line for a preset's measurements."""
    amp_note = " (bf16 amp)" if amp and device.type == "cuda" else ""
    parts = [f"{row['preset']} on {device}{amp_note}:"]
    if "bc" in row:
        bc = row["bc"]
        parts.append(
            f"BC {bc['samples_per_s']:.0f} samples/s end to end, "
            f"{bc['network_only_samples_per_s']:.0f} network only "
            f"({bc['parameters'] / 1e6:.2f}M params);"
        )
    if "ppo" in row:
        ppo = row["ppo"]
        parts.append(
            f"PPO {ppo['steps_per_s']:.0f} env steps/s"
            if "steps_per_s" in ppo
            else f"PPO skipped ({ppo['skipped']})"
        )
    return " ".join(parts)


if __name__ == "__main__":
    main()
