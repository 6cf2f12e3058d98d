"""Network-only behaviour-cloning throughput of a policy preset: samples (frames) per second.

    python bench/policy_throughput.py --preset tiny --batch 128
    python bench/policy_throughput.py --preset small --batch 128 --json

Each update is what the BC trainer does on one mini-batch: a rollout of --seq steps is split by
environments, so a mini-batch of --batch frames is --batch / --seq whole sequences. On random,
ready-made inputs at the preset's resolution (with a few episode starts): forward_sequence,
cross-entropy, backward, grad-norm clip, Adam step. No simulator, no data loading. The machine
may be shared, so samples_per_s is from the median update (and the best one is printed too).
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import json
import sys
import time
from pathlib import Path

import torch
import torch.nn.functional as F

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from pirlnav.policy.config import PRESETS, preset  # noqa: E402
from pirlnav.policy.net import ObjectNavPolicy  # noqa: E402


def random_batch(policy: ObjectNavPolicy, t_len: int, n: int, g: torch.Generator) -> dict:
    """Random observations (T, N, ...), previous actions, masks and labels for one update."""
    cfg = policy.cfg
    s = cfg.image_size
    obs = {
        "rgb": torch.randint(0, 256, (t_len, n, s, s, 3), generator=g, dtype=torch.uint8),
        "depth": torch.rand(t_len, n, s, s, 1, generator=g),
        "gps": torch.randn(t_len, n, 2, generator=g),
        "compass": torch.rand(t_len, n, 1, generator=g) * 6.28 - 3.14,
        "objectgoal": torch.randint(0, cfg.num_goals, (t_len, n, 1), generator=g),
    }
    masks = (torch.rand(t_len, n, generator=g) > 1 / 100).float()  # ~100-step episodes
    actions = torch.randint(0, cfg.num_actions, (t_len, n), generator=g)
    prev = torch.randint(0, cfg.num_actions, (t_len, n), generator=g)
    return {"obs": obs, "prev": prev, "masks": masks, "actions": actions}


def main() -> None:
    """Time BC updates and print a line or one JSON object."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--preset", default="tiny", choices=sorted(PRESETS))
    ap.add_argument("--batch", type=int, default=128, help="frames per mini-batch")
    ap.add_argument("--seq", type=int, default=64, help="rollout length (sequence length)")
    ap.add_argument("--updates", type=int, default=10, help="timed updates (after 2 warm-up)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--augment", action="store_true", help="include RGB augmentation")
    ap.add_argument("--device", default="cpu")
    ap.add_argument(
        "--set",
        nargs="*",
        default=[],
        metavar="FIELD=VALUE",
        help="override PolicyConfig fields, e.g. hidden_size=512",
    )
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    t_len = min(args.seq, args.batch)
    n = max(1, args.batch // t_len)
    overrides = {k: ast.literal_eval(v) for k, v in (kv.split("=", 1) for kv in args.set)}
    policy = ObjectNavPolicy(dataclasses.replace(preset(args.preset), **overrides)).to(device)
    # fused: one kernel over all tensors; on 2 CPU cores ~7x faster than the default per-tensor
    # loop for the tiny preset's 2.4M parameters.
    opt = torch.optim.Adam(policy.parameters(), lr=1e-3, eps=1e-5, fused=True)
    g = torch.Generator().manual_seed(0)
    aug_g = torch.Generator(device=device).manual_seed(1) if args.augment else None
    batch = random_batch(policy, t_len, n, g)
    obs = {k: v.to(device) for k, v in batch["obs"].items()}
    prev, masks, actions = (batch[k].to(device) for k in ("prev", "masks", "actions"))

    def update() -> float:
        h0 = policy.initial_hidden(n, device)
        logits, _, _ = policy.forward_sequence(obs, prev, masks, h0, aug_g)
        loss = F.cross_entropy(logits.flatten(0, 1), actions.flatten())
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(policy.parameters(), 0.2)
        opt.step()
        return loss.item()

    for _ in range(2):
        update()
    times = []
    for _ in range(args.updates):
        t0 = time.perf_counter()
        update()  # .item() inside waits for the device
        times.append(time.perf_counter() - t0)
    times.sort()
    median, best = times[len(times) // 2], times[0]
    result = {
        "preset": args.preset,
        "overrides": overrides,
        "image_size": policy.cfg.image_size,
        "params": sum(p.numel() for p in policy.parameters()),
        "batch": t_len * n,
        "seq": t_len,
        "envs_per_batch": n,
        "threads": torch.get_num_threads(),
        "augment": args.augment,
        "device": str(device),
        "ms_per_update": 1000 * median,
        "samples_per_s": t_len * n / median,
        "samples_per_s_best": t_len * n / best,
    }
    if args.json:
        print(json.dumps(result))
    else:
        print(
            f"{args.preset} @ {result['image_size']}px, {result['params'] / 1e6:.2f}M params, "
            f"batch {result['batch']} ({n} x {t_len}): {result['samples_per_s']:.0f} samples/s, "
            f"{result['ms_per_update']:.1f} ms/update"
        )


if __name__ == "__main__":
    main()
