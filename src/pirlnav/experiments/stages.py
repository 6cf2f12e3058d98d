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

from pirlnav.experts.demos import demo_meta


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


STAMP = "stage.json"
"""A stage's stamp in its output folder: the command line and the inputs that made it."""
UNKEYED = {"--resume": 0, "--max-updates": 1}
"""Flags (and how many values follow) that say how a command runs, not what it makes."""


def signature(path: Path) -> dict | None:
    """Size and modification time of an input file (None when missing)."""
    try:
        st = Path(path).stat()
    except FileNotFoundError:
        return None
    return {"size": st.st_size, "mtime_ns": st.st_mtime_ns}


def stage_key(argv: list[str], inputs: tuple[Path, ...] = ()) -> dict:
    """What an output is made from: its command line (less UNKEYED flags) and the signatures
    of its input files (a checkpoint written again is a new input)."""
    argv, kept, i = [str(a) for a in argv], [], 0
    while i < len(argv):
        skip = UNKEYED.get(argv[i])
        if skip is None:
            kept.append(argv[i])
        i += 1 + (skip or 0)
    return {"argv": kept, "inputs": {str(p): signature(p) for p in inputs}}


def stamp_matches(folder: Path, key: dict) -> bool:
    """The folder's stamp says it was made by exactly `key`."""
    path = Path(folder) / STAMP
    try:
        return json.loads(path.read_text()) == key
    except (FileNotFoundError, ValueError):
        return False


def write_stamp(folder: Path, key: dict) -> None:
    """Record what the folder is made from."""
    from pirlnav.atomic import write_text_atomic

    Path(folder).mkdir(parents=True, exist_ok=True)
    write_text_atomic(Path(folder) / STAMP, json.dumps(key, indent=1))


def set_aside_if_stale(folder: Path, key: dict, out=None) -> None:
    """Move a folder made by another command line or inputs to FOLDER.stale-N, so the stage
    starts afresh instead of resuming or reporting it."""
    folder = Path(folder)
    if folder.exists() and any(folder.iterdir()) and not stamp_matches(folder, key):
        n = 1
        while folder.with_name(f"{folder.name}.stale-{n}").exists():
            n += 1
        dest = folder.with_name(f"{folder.name}.stale-{n}")
        folder.rename(dest)
        print(f"{folder}: made by other settings; moved to {dest.name}, starting afresh",
              file=out or sys.stdout)  # fmt: skip


def train_done(run: Path, argv: list[str], steps: int) -> bool:
    """A training stage is done: its run folder was made by `argv` and reached `steps`."""
    return stamp_matches(run, stage_key(argv)) and run_reached(run, steps)


def run_training(main: Callable[[list[str]], None], run: Path, argv: list[str]) -> None:
    """Run a training command (bc, finetune) into `run`: resumed when the folder was begun by
    the same command line, started afresh (the old one set aside) when not."""
    key = stage_key(argv)
    set_aside_if_stale(run, key)
    write_stamp(run, key)
    main([*argv, *(["--resume"] if (run / "checkpoints" / "last.pt").exists() else [])])


def output_done(out: Path, argv: list[str], inputs: tuple[Path, ...] = (),
                made: str = "results.json") -> bool:  # fmt: skip
    """A stage writing into `out` is done: its file `made` exists and the folder was made by
    `argv` from the inputs as they are now (a retrained or extended run makes it stale)."""
    return (Path(out) / made).exists() and stamp_matches(out, stage_key(argv, inputs))


def run_output_stage(main: Callable[[list[str]], None], out: Path, argv: list[str],
                     inputs: tuple[Path, ...] = ()) -> None:  # fmt: skip
    """Run a command (eval, episodes) into `out`, then stamp it with its command line and
    inputs (afterwards: such commands may replace the whole folder); a folder made otherwise
    is set aside first."""
    key = stage_key(argv, inputs)
    set_aside_if_stale(out, key)
    main(argv)
    write_stamp(out, key)


def demo_count(folder: Path) -> int:
    """Demos in a demo dataset folder (0 when it has none yet)."""
    meta = demo_meta(folder)
    return meta["demos"] if meta else 0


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
