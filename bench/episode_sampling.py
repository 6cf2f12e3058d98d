"""Seconds to make a split's episodes (houses generated into an empty cache, then sampled), in
one process and in one per worker; the quickstart's train split is 400 houses x 20 episodes.

    python bench/episode_sampling.py                      # 400 S train houses, 1 and 2 workers
    python bench/episode_sampling.py --houses 64 --json

Each timing starts from an empty data folder, as the quickstart's first stage does; a second
timing per worker count reuses the cache it made (sampling only). The datasets must be equal.
"""

from __future__ import annotations

import argparse
import gzip
import json
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from pirlnav.api import make_episodes  # noqa: E402


def timed(data: Path, houses: int, workers: int) -> tuple[float, bytes]:
    """Seconds of one make_episodes call and the (decompressed) split it wrote."""
    out = data / f"episodes-{workers}-{time.perf_counter_ns()}"
    t = time.perf_counter()
    r = make_episodes(
        "train",
        houses=houses,
        per_house=20,
        out=out,
        data_dir=data,
        progress=False,
        workers=workers,
    )
    seconds = time.perf_counter() - t
    files = [Path(r.path), *sorted((out / "content").glob("*.json.gz"))]
    return seconds, b"".join(gzip.decompress(p.read_bytes()) for p in files)  # no gzip mtime


def main() -> None:
    """Print the timings (or one JSON object)."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--houses", type=int, default=400, help="train houses (x 20 episodes)")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    result, first = {"houses": args.houses}, None
    for w in args.workers:
        with tempfile.TemporaryDirectory() as tmp:
            cold, files = timed(Path(tmp), args.houses, w)
            warm, again = timed(Path(tmp), args.houses, w)
        if first is None:
            first = files
        if files != first or again != first:
            sys.exit(f"episode_sampling: {w} workers wrote other episodes than {args.workers[0]}")
        result[f"workers_{w}"] = {"empty_cache_s": cold, "cached_houses_s": warm}
    if args.json:
        print(json.dumps(result))
        return
    base = result[f"workers_{args.workers[0]}"]["empty_cache_s"]
    for w in args.workers:
        r = result[f"workers_{w}"]
        print(
            f"{args.houses} houses, {w} worker(s): {r['empty_cache_s']:.1f} s from an empty "
            f"cache ({base / r['empty_cache_s']:.2f}x), {r['cached_houses_s']:.1f} s with the "
            "houses cached"
        )


if __name__ == "__main__":
    main()
