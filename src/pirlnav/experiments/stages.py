"""A pipeline of cached stages with one progress display: the stage, its estimate, time left.

Each stage says how to tell it is done (its output exists) and how to run it; a stage that is
done is skipped, so a second run, or a run after an interruption, picks up where it stopped
(the long stages, BC and RL, also resume inside themselves from their last checkpoint).
Time left is the remaining stages' estimates scaled by how fast the finished ones ran against
theirs (smoothed by a prior of PRIOR_S seconds run as estimated).
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path


PRIOR_S = 120.0
"""Seconds of 'as estimated' the pace starts from, so one quick stage does not rescale all."""


@dataclass
class Stage:
    """One step of a pipeline."""

    name: str
    estimate_s: float
    """Rough seconds on the 2-core reference machine (for the time-left display)."""
    done: Callable[[], bool]
    run: Callable[[], None]


def last_step(run: Path) -> int:
    """Env steps of a run folder's last metrics line (0 without one or without a checkpoint)."""
    meta = run / "metrics.jsonl"
    lines = meta.read_text().splitlines() if meta.exists() else []
    if not lines or not (run / "checkpoints" / "last.pt").exists():
        return 0
    return json.loads(lines[-1])["step"]


def run_reached(run: Path, steps: int) -> bool:
    """A run folder whose last checkpoint reached `steps` (> 0)."""
    return last_step(run) >= steps


def demo_count(folder: Path) -> int:
    """Demos in a demo dataset folder (0 when it has none yet)."""
    meta = folder / "meta.json"
    return json.loads(meta.read_text())["demos"] if meta.exists() else 0


def fmt_seconds(s: float) -> str:
    """'45 s', '3.2 min' or '1.5 h'."""
    if s < 90:
        return f"{s:.0f} s"
    if s < 5400:
        return f"{s / 60:.1f} min"
    return f"{s / 3600:.1f} h"


def run_stages(stages: list[Stage], title: str, out=None) -> dict[str, float]:
    """Run the stages not yet done, in order; returns seconds per stage run (0 when cached)."""
    out = out or sys.stdout
    seconds: dict[str, float] = {}
    spent = estimated = 0.0
    n = len(stages)
    t_start = time.perf_counter()
    for i, stage in enumerate(stages):
        if stage.done():
            seconds[stage.name] = 0.0
            print(f"[{title} {i + 1}/{n}] {stage.name}: done already, skipped", file=out)
            continue
        pace = (spent + PRIOR_S) / (estimated + PRIOR_S)  # short stages barely move it
        left = pace * sum(s.estimate_s for s in stages[i:] if not s.done())
        print(f"[{title} {i + 1}/{n}] {stage.name} (about {fmt_seconds(pace * stage.estimate_s)};"
              f" about {fmt_seconds(left)} left in all)", file=out, flush=True)  # fmt: skip
        t0 = time.perf_counter()
        stage.run()
        seconds[stage.name] = time.perf_counter() - t0
        spent += seconds[stage.name]
        estimated += stage.estimate_s
    print(f"[{title}] finished in {fmt_seconds(time.perf_counter() - t_start)}", file=out)
    return seconds
