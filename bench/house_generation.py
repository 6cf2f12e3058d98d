"""Mean generation time of S and M houses over 5 seeds each (`--json` for one JSON object)."""

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from pirlnav.sim.generate import generate_house


def mean_seconds(preset: str, seeds: range, voxel_size: float) -> float:
    """Mean wall time of generate_house over seeds."""
    times = []
    for seed in seeds:
        t = time.perf_counter()
        generate_house(preset, seed, voxel_size)
        times.append(time.perf_counter() - t)
    return sum(times) / len(times)


def main() -> None:
    """Print the timings."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--voxel-size", type=float, default=0.1)
    args = parser.parse_args()
    generate_house("S", 0, args.voxel_size)  # warm imports and caches
    result = {f"{p}_seconds": mean_seconds(p, range(5), args.voxel_size) for p in ("S", "M")}
    if args.json:
        print(json.dumps(result))
    else:
        for key, value in result.items():
            print(
                f"{key[0]} house ({args.voxel_size} m voxels): "
                f"{value * 1000:.1f} ms mean over 5 seeds"
            )


if __name__ == "__main__":
    main()
