"""A pipeline of cached stages with one progress display: the stage, its estimate, time left.

Each stage says how to tell it is done (its output exists) and how to run it; a stage that is
done is skipped, so a second run, or a run after an interruption, picks up where it stopped
(the long stages, BC and RL, also resume inside themselves from their last checkpoint).
Time left is the remaining stages' estimates scaled by how fast the finished ones ran against
theirs: the median of their time / estimate ratios, weighted by their estimates, with a prior of
PRIOR_S seconds run as estimated. A median, so that one stage slowed by a pause (SIGSTOP, a
suspended laptop) or by a job beside it does not inflate every later estimate. Each stage is
scaled by the finished stages of its own kind (a source's demos, BC, RL, evaluation:
`Stage.kind`), and by all finished stages until one of its kind has finished: an estimate that
is off for one kind (SP demos took half of FE's estimate) then rescales that kind alone, not
every 45-minute BC after it.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, is_dataclass
from pathlib import Path

from pirlnav.experts.demos import demo_meta
from pirlnav.layout import last_checkpoint

PRIOR_S = 120.0
"""Seconds of 'as estimated' the pace starts from, so one quick stage does not rescale all."""


@dataclass
class Stage:
    """One step of a pipeline."""

    name: str
    estimate_s: float
    """Rough seconds on the 2-core reference machine (for the time-left display)."""
    done: Callable[[], bool]
    run: Callable[[], bool | None]
    """Makes the output; returns True when it copied it instead of doing the work (`adopt_twin`),
    so that its time does not count in the pace."""
    twin: Callable[[], Path | None] | None = None
    """The finished run `run` would copy instead of training (`copyable_twin`), if any: such a
    stage costs seconds, not its estimate (the time left and `plan_stages` say so)."""
    progress: Callable[[], float] | None = None
    """The fraction of its work already done (a training run interrupted and resumed), which
    the time left does not count."""
    kind: str = ""
    """What work it is ("demo-fe", "demo-sp", "bc", "rl", "eval"; "" for the rest): the time left
    scales it by the pace of finished stages of the same kind (module docstring)."""

    def done_fraction(self) -> float:
        """`progress()` in [0, 1] (0 without one)."""
        return 0.0 if self.progress is None else min(max(self.progress(), 0.0), 1.0)

    def work_left_s(self) -> float:
        """Its estimate less the part already done, were it to run (not asking `done` or
        `twin`)."""
        return self.estimate_s * (1.0 - self.done_fraction())

    def seconds_left(self) -> float:
        """Its estimate for the work left; 0 when done or when it would copy a twin."""
        if self.done() or (self.twin is not None and self.twin() is not None):
            return 0.0
        return self.work_left_s()


def last_step(run: Path) -> int:
    """Env steps of a run folder's last checkpoint (0 without one): its own count where it
    holds one, since a run killed between checkpoints has metrics lines past it (a resume
    drops them and goes on from the checkpoint); else the last metrics line's."""
    from pirlnav.layout import checkpoint_file, checkpoint_steps

    ckpt = checkpoint_file(run)
    if not ckpt.exists():
        return 0
    steps = checkpoint_steps(ckpt)
    if steps is not None:
        return steps
    meta = run / "metrics.jsonl"
    lines = meta.read_text().splitlines() if meta.exists() else []
    return json.loads(lines[-1])["step"] if lines else 0


def run_reached(run: Path, steps: int) -> bool:
    """A run folder whose last checkpoint reached `steps` (> 0)."""
    return last_step(run) >= steps


STAMP = "stage.json"
"""A stage's stamp in its output folder: the API call and the inputs that made it."""
UNKEYED = ("resume", "max_updates", "progress")
"""Arguments that say how a call runs, not what it makes."""
UNKEYED_FIELDS = ("device", "frame_cache")
"""Config fields that say where a call runs (a run begun on a GPU may finish on the CPU) or
where its batches come from when they are the same either way (BC's frame cache)."""


UNSTAMPED_DEFAULTS = {"elevation": False, "distance_head": False, "distance_aux": 0.0}
"""Config fields added after runs were stamped, left out of a key at these values: the stamps
of runs made before the field existed (so with this value) still match."""


def jsonable(value):
    """A JSON form of an API argument: configs as dicts, paths as strings, tuples as lists."""
    if is_dataclass(value) and not isinstance(value, type):
        return jsonable(
            {
                k: v
                for k, v in asdict(value).items()
                if k not in UNKEYED_FIELDS
                and not (k in UNSTAMPED_DEFAULTS and v == UNSTAMPED_DEFAULTS[k])
            }
        )
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    return value


@dataclass(frozen=True)
class Call:
    """One call of a `pirlnav.api` function that a stage makes: the function and its keyword
    arguments. Path-like arguments are resolved when the call runs (a demo folder may be
    chosen only then); `key()` is what the call's output is stamped with."""

    fn: Callable
    kwargs: dict = field(default_factory=dict)

    def __call__(self, **extra):
        def resolved(v):
            if isinstance(v, list):
                return [resolved(x) for x in v]
            return Path(os.fspath(v)) if isinstance(v, os.PathLike) else v

        return self.fn(**{**{k: resolved(v) for k, v in self.kwargs.items()}, **extra})

    def key(self) -> dict:
        """The function's name and its arguments less UNKEYED, in JSON form."""
        return {
            "call": self.fn.__name__,
            "args": {k: jsonable(v) for k, v in sorted(self.kwargs.items()) if k not in UNKEYED},
        }


def signature(path: Path) -> dict | None:
    """Size and modification time of an input file (None when missing)."""
    try:
        st = Path(path).stat()
    except FileNotFoundError:
        return None
    return {"size": st.st_size, "mtime_ns": st.st_mtime_ns}


def stage_key(call: Call, inputs: tuple[Path, ...] = ()) -> dict:
    """What an output is made from: its API call and the signatures of its input files (a
    checkpoint written again is a new input)."""
    return {**call.key(), "inputs": {str(p): signature(p) for p in inputs}}


RENAMED_ARGS = {"preset": "house_preset"}
"""API keywords renamed since stamps were written: old name -> new (make_episodes' and
collect_demos' house preset; configs' own renames are learn.configs.RENAMED_FIELDS)."""


def upgrade_stamp(stamp):
    """A stamp as read, with the names it was written under before a rename given their new
    ones, so that a stage finished before the rename stays done."""
    from pirlnav.learn.configs import upgrade_fields

    args = stamp.get("args") if isinstance(stamp, dict) else None
    if not isinstance(args, dict):
        return stamp
    args = {RENAMED_ARGS.get(k, k): v for k, v in args.items()}
    if isinstance(args.get("cfg"), dict):
        args["cfg"] = upgrade_fields(args["cfg"])
    return {**stamp, "args": args}


def read_stamp(folder: Path):
    """The folder's stamp, upgraded (`upgrade_stamp`); None when it has none or it is not JSON."""
    try:
        return upgrade_stamp(json.loads((Path(folder) / STAMP).read_text()))
    except (FileNotFoundError, ValueError):
        return None


def stamp_matches(folder: Path, key: dict) -> bool:
    """The folder's stamp says it was made by exactly `key`."""
    return read_stamp(folder) == key


def write_stamp(folder: Path, key: dict) -> None:
    """Record what the folder is made from."""
    from pirlnav.atomic import write_text_atomic

    Path(folder).mkdir(parents=True, exist_ok=True)
    write_text_atomic(Path(folder) / STAMP, json.dumps(key, indent=1))


def set_aside_if_stale(folder: Path, key: dict, out=None) -> None:
    """Move a folder made by another call or inputs to FOLDER.stale-N, so the stage starts
    afresh instead of resuming or reporting it."""
    folder = Path(folder)
    if folder.exists() and any(folder.iterdir()) and not stamp_matches(folder, key):
        n = 1
        while folder.with_name(f"{folder.name}.stale-{n}").exists():
            n += 1
        dest = folder.with_name(f"{folder.name}.stale-{n}")
        folder.rename(dest)
        print(
            f"{folder}: made by other settings; moved to {dest.name}, starting afresh",
            file=out or sys.stdout,
        )


def trained_fraction(run: Path, call: Call, steps: int) -> float:
    """How far a training stage's run folder got, made by `call`, towards `steps` (0 when it
    was made otherwise: it starts afresh)."""
    return min(last_step(run) / steps, 1.0) if stamp_matches(run, stage_key(call)) else 0.0


def train_done(run: Path, call: Call, steps: int) -> bool:
    """A training stage is done: its run folder was made by `call` and reached `steps`."""
    return stamp_matches(run, stage_key(call)) and run_reached(run, steps)


def run_training(run: Path, call: Call, **extra) -> None:
    """Run a training call (train_bc, finetune) into `run`: resumed when the folder was begun
    by the same call, started afresh (the old one set aside) when not. `extra`: UNKEYED
    arguments such as max_updates."""
    key = stage_key(call)
    set_aside_if_stale(run, key)
    write_stamp(run, key)
    call(resume=last_checkpoint(run).exists(), **extra)


SAVING_FIELDS = ("checkpoint_every",)
"""Config fields that say when a run saves, not what it learns (the same run either way: the
resumed-pieces test in tests/experiments/test_reproduce.py)."""


def same_training(a: dict, b: dict, digests: dict | None = None) -> bool:
    """Two training stamps make the same run: equal but for the run's name, SAVING_FIELDS and
    where the policy they start from (`init`) lies, so long as it is the same policy
    (`policy_digest`): RL from table2's BC and from a bit-identical copy of it is one run.
    `digests`: a memo of checkpoint digests by path, for a search over many stamps."""

    def core(key: dict) -> dict:
        args = {k: v for k, v in key.get("args", {}).items() if k not in ("name", "init")}
        if isinstance(args.get("cfg"), dict):
            args["cfg"] = {k: v for k, v in args["cfg"].items() if k not in SAVING_FIELDS}
        return {**key, "args": args}

    if core(a) != core(b):
        return False
    init_a, init_b = (k.get("args", {}).get("init") for k in (a, b))
    if init_a == init_b:
        return True
    if init_a is None or init_b is None:
        return False
    from pirlnav.learn.runs import policy_digest

    memo = {} if digests is None else digests
    for init in (init_a, init_b):
        if init not in memo:
            memo[init] = policy_digest(init)
    return memo[init_a] is not None and memo[init_a] == memo[init_b]


def init_unchanged(run: Path, key: dict) -> bool:
    """The policy a finished run started from (its stamp's `init`) is not newer than the run's
    stamp, so it is still the policy the run was trained from (no `init`: True)."""
    from pirlnav.layout import checkpoint_file

    init = key.get("args", {}).get("init")
    if init is None:
        return True
    ckpt = checkpoint_file(init)
    return ckpt.is_file() and ckpt.stat().st_mtime_ns <= (run / STAMP).stat().st_mtime_ns


def finished_twin(run: Path, key: dict, steps: int, runs: Path) -> Path | None:
    """Another run folder under `runs` made by the same training as the stage key `key`
    (`same_training`) that reached `steps`: the quickstart's BC and reproduce's, table2's and
    scaling's largest, or the RL runs from them, are one run (None when there is none; set-aside
    .stale- folders never count, nor a run whose starting policy was written after it began)."""
    run = Path(run).resolve()
    digests: dict = {}  # the stage's own starting checkpoint is read once, not per stamp
    for stamp in sorted(Path(runs).rglob(STAMP)):
        other = stamp.parent.resolve()
        if other == run or any(".stale-" in part for part in other.parts):
            continue
        theirs = read_stamp(other)
        if (
            isinstance(theirs, dict)
            and theirs.get("call") == key.get("call")
            and run_reached(other, steps)
            and same_training(theirs, key, digests)
            and init_unchanged(other, theirs)
        ):
            return other
    return None


def copyable_twin(run: Path, call: Call, steps: int, runs: Path) -> Path | None:
    """The `finished_twin` that `adopt_twin` would copy into `run`: None when `run` holds
    progress of `call` of its own (it resumes instead) or when there is no twin."""
    key = stage_key(call)
    if stamp_matches(run, key) and last_step(run) > 0:
        return None  # its own progress: resumed as usual
    return finished_twin(run, key, steps, runs)


def adopt_twin(run: Path, call: Call, steps: int, runs: Path, out=None) -> bool:
    """When `run` holds no progress of `call` and a `finished_twin` exists, copy the twin into
    `run` (its config.json given the call's SAVING_FIELDS and starting checkpoint, `from`, and
    the twin's folder as `copied_from`), stamp it as made by `call` and return True: the same
    run without training it again. False when there is nothing to copy."""
    run = Path(run)
    key = stage_key(call)
    twin = copyable_twin(run, call, steps, runs)
    if twin is None:
        return False
    set_aside_if_stale(run, key, out)
    tmp = run.with_name(f"{run.name}.copying")
    shutil.rmtree(tmp, ignore_errors=True)
    shutil.copytree(twin, tmp)
    config, cfg = tmp / "config.json", call.kwargs.get("cfg")
    if config.exists():  # a resume of the copy saves as `call` says; it says what it copied
        saved = json.loads(config.read_text())
        if cfg is not None:
            saved.update({f: getattr(cfg, f) for f in SAVING_FIELDS if hasattr(cfg, f)})
        if "init" in call.kwargs and "from" in saved:
            saved["from"] = str(call.kwargs["init"])
        saved["copied_from"] = str(twin)
        config.write_text(json.dumps(saved, indent=1, default=str))
    write_stamp(tmp, key)
    shutil.rmtree(run, ignore_errors=True)  # empty, or made by this call with no progress
    tmp.rename(run)
    print(
        f"{run}: the same training as {twin}, which finished; copied, not trained again",
        file=out or sys.stdout,
    )
    return True


def output_done(
    out: Path, call: Call, inputs: tuple[Path, ...] = (), made: str = "results.json"
) -> bool:
    """A stage writing into `out` is done: its file `made` exists and the folder was made by
    `call` from the inputs as they are now (a retrained or extended run makes it stale)."""
    return (Path(out) / made).exists() and stamp_matches(out, stage_key(call, inputs))


def run_output_stage(out: Path, call: Call, inputs: tuple[Path, ...] = ()) -> None:
    """Run a call (evaluate, make_episodes) into `out`, then stamp it with the call and its
    inputs (afterwards: such calls may replace the whole folder); a folder made otherwise is
    set aside first."""
    key = stage_key(call, inputs)
    set_aside_if_stale(out, key)
    call()
    write_stamp(out, key)


def plan_stages(stages: list[Stage], title: str, out=None) -> float:
    """Print what running the stages would do, one line each (done, copied from a finished
    twin, or to run with its estimate on the 2-core reference machine), and the total; returns
    the estimated seconds of what is left. Runs nothing."""
    out = out or sys.stdout
    total, n = 0.0, len(stages)
    for i, stage in enumerate(stages):
        done = stage.done()
        twin = None if done or stage.twin is None else stage.twin()
        if done:
            what = "done"
        elif twin is not None:
            what = f"copied from {twin} (the same training, finished)"
        else:
            left, part = stage.work_left_s(), stage.done_fraction()
            what = f"to run, about {fmt_seconds(left)}" + (
                f" (resumes {part:.0%} of the way)" if part > 0 else ""
            )
            total += left
        print(f"[{title} {i + 1}/{n}] {stage.name}: {what}", file=out)
    left = (
        f"about {fmt_seconds(total)} left in all on the 2-core reference machine"
        if total
        else "nothing left to run"
    )
    print(f"[{title}] {left} (a plan: nothing was run)", file=out)
    return total


def demo_count(folder: Path) -> int:
    """Demos in a demo dataset folder (0 when it has none yet)."""
    meta = demo_meta(folder)
    return meta["demos"] if meta else 0


class FirstDemos:
    """os.PathLike of the folder holding exactly the first n demos of a dataset, resolved when
    a stage runs or its key is taken: the full dataset when it holds exactly n, else the
    subset folder beside it (written by the stage `stage()` returns)."""

    def __init__(self, full: Path, n: int):
        self.full, self.n = Path(full), n
        self.sub = self.full.parent / f"train-first{n}"

    def __fspath__(self) -> str:
        return str(self.full if demo_count(self.full) == self.n else self.sub)

    def stage(self, name: str) -> Stage:
        """The stage that writes the subset folder when the dataset holds more than n."""
        from pirlnav.experts.demos import write_first_demos

        return Stage(
            name,
            2,
            lambda: demo_count(self.full) == self.n or demo_count(self.sub) == self.n,
            lambda: write_first_demos(self.full, self.sub, self.n),
        )


def one_or_all(paths: list):
    """A run's input folders: one alone, as before presets existed (so its stage keys stay
    the same), or all of them."""
    return paths[0] if len(paths) == 1 else paths


def fmt_seconds(s: float) -> str:
    """'45 s', '3.2 min' or '1.5 h'."""
    if s < 90:
        return f"{s:.0f} s"
    if s < 5400:
        return f"{s / 60:.1f} min"
    return f"{s / 3600:.1f} h"


def pace(finished: list[tuple[float, float]]) -> float:
    """Time / estimate of the finished stages, `(seconds, estimate)` each: the weighted median
    of their ratios (weights: the estimates), with PRIOR_S seconds at ratio 1 among them."""
    ratios = sorted([(1.0, PRIOR_S)] + [(t / e, e) for t, e in finished if e > 0])
    half, seen = sum(w for _, w in ratios) / 2, 0.0
    for ratio, w in ratios:
        seen += w
        if seen >= half:
            return ratio
    return ratios[-1][0]


def kind_pace(finished: dict[str, list[tuple[float, float]]], kind: str) -> float:
    """`pace` of the finished stages of `kind` (`finished` by kind), or of all of them while
    none of that kind has finished."""
    own = finished.get(kind)
    return pace(own if own else [f for fs in finished.values() for f in fs])


def run_stages(stages: list[Stage], title: str, out=None) -> dict[str, float]:
    """Run the stages not yet done, in order; returns seconds per stage run (0 when cached)."""
    out = out or sys.stdout
    repeated = sorted(name for name, k in Counter(s.name for s in stages).items() if k > 1)
    if repeated:  # seconds are keyed by name
        raise ValueError(f"stage names repeat: {repeated}")
    seconds: dict[str, float] = {}
    finished: dict[str, list[tuple[float, float]]] = {}  # (seconds, estimate) by kind
    n = len(stages)
    t_start = time.perf_counter()
    for i, stage in enumerate(stages):
        if stage.done():
            seconds[stage.name] = 0.0
            print(f"[{title} {i + 1}/{n}] {stage.name}: done already, skipped", file=out)
            continue
        own = stage.seconds_left()  # a twin search each: the current stage's made once
        rate = kind_pace(finished, stage.kind)
        left = rate * own + sum(
            kind_pace(finished, s.kind) * s.seconds_left() for s in stages[i + 1 :]
        )
        this = f"about {fmt_seconds(rate * own)}" if own else "a copy of the same finished run"
        print(
            f"[{title} {i + 1}/{n}] {stage.name} ({this}; about {fmt_seconds(left)} left in all)",
            file=out,
            flush=True,
        )
        t0 = time.perf_counter()
        estimate = stage.work_left_s()  # what this run does
        copied = stage.run() is True
        seconds[stage.name] = time.perf_counter() - t0
        print(
            f"[{title} {i + 1}/{n}] {stage.name}: took {fmt_seconds(seconds[stage.name])}"
            + (" (copied)" if copied else ""),
            file=out,
            flush=True,
        )
        if not copied:
            finished.setdefault(stage.kind, []).append((seconds[stage.name], estimate))
    print(f"[{title}] finished in {fmt_seconds(time.perf_counter() - t_start)}", file=out)
    return seconds
