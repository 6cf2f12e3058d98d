"""Where everything lives under the data folder, and how checkpoints are written and read.

The one place that spells the layout; every other module asks it:

    DATA/houses/                          generated houses (a cache; `sim.generate`)
    DATA/episodes/BENCHMARK/PRESET/SPLIT/ episode splits (Habitat json.gz)
    DATA/demos/BENCHMARK/SOURCE/PRESET/SPLIT/  demo datasets (Habitat-Web json.gz + index.npz)
    DATA/frames/DIGEST/                   BC's rendered demo frames (`learn.demo_frames`)
    DATA/runs/NAME/                       a training run: config.json, metrics.jsonl, tb/,
                                          checkpoints/last.pt (+ ckpt-STEP.pt kept ones)
    DATA/evals/NAME/                      an evaluation (results.json, episodes.jsonl, videos)
    DATA/reproduce/EXPERIMENT/            a paper experiment's report

Checkpoints are torch pickles written through a temporary file and a rename (`save_atomic`),
so a run killed at any moment keeps its last complete one. On the ground floor with atomic.py:
it imports nothing of pirlnav but that (torch only when a checkpoint is read or written).
"""

from __future__ import annotations

import os
from pathlib import Path

from pirlnav.atomic import atomic_path

PathLike = str | os.PathLike

CHECKPOINTS = "checkpoints"
"""A run's checkpoint folder, under the run folder."""
LAST = "last.pt"
"""The newest checkpoint of a run (rewritten every `checkpoint_every` updates)."""


class RunError(ValueError):
    """A run folder or checkpoint is unusable; the message names the file."""


# -- folders under DATA -----------------------------------------------------------------------


def houses_dir(data_dir: PathLike) -> Path:
    """DATA/houses: the house cache (every benchmark's generator, by version subfolder)."""
    return Path(data_dir) / "houses"


def episodes_dir(data_dir: PathLike, preset: str, split: str, benchmark: str = "v2") -> Path:
    """DATA/episodes/BENCHMARK/PRESET/SPLIT: where `make_episodes` writes a split by default
    (SPLIT may be a named folder such as `quickstart-default/val`)."""
    return Path(data_dir) / "episodes" / benchmark / preset / split


def demos_dir(
    data_dir: PathLike, source: str, preset: str, split: str, benchmark: str = "v2"
) -> Path:
    """DATA/demos/BENCHMARK/SOURCE/PRESET/SPLIT: where `pirlnav demos` writes a dataset."""
    return Path(data_dir) / "demos" / benchmark / source / preset / split


def frames_dir(data_dir: PathLike) -> Path:
    """DATA/frames: BC's frame caches, one folder per key digest."""
    return Path(data_dir) / "frames"


def runs_dir(data_dir: PathLike) -> Path:
    """DATA/runs: training runs (and the quickstart's and reproduce's run trees)."""
    return Path(data_dir) / "runs"


def run_dir(data_dir: PathLike, name: str) -> Path:
    """DATA/runs/NAME: one training run (NAME may have folders: `quickstart/bc`)."""
    return runs_dir(data_dir) / name


def evals_dir(data_dir: PathLike, name: str) -> Path:
    """DATA/evals/NAME: an evaluation's default output folder."""
    return Path(data_dir) / "evals" / name


def reproduce_dir(data_dir: PathLike, experiment: str) -> Path:
    """DATA/reproduce/EXPERIMENT: a paper experiment's report folder."""
    return Path(data_dir) / "reproduce" / experiment


# -- checkpoints ------------------------------------------------------------------------------


def checkpoints_dir(run: PathLike) -> Path:
    """RUN/checkpoints."""
    return Path(run) / CHECKPOINTS


def last_checkpoint(run: PathLike) -> Path:
    """RUN/checkpoints/last.pt."""
    return checkpoints_dir(run) / LAST


def kept_checkpoint(run: PathLike, step: int) -> Path:
    """RUN/checkpoints/ckpt-STEP.pt (STEP zero-padded to 10 digits: names sort by step)."""
    return checkpoints_dir(run) / f"ckpt-{step:010d}.pt"


def checkpoint_file(path: PathLike) -> Path:
    """A checkpoint .pt as given, or a run folder's checkpoints/last.pt."""
    path = Path(path)
    return last_checkpoint(path) if path.is_dir() else path


def save_atomic(obj, path: PathLike) -> None:
    """torch.save through a temporary file and a rename."""
    import torch

    with atomic_path(path) as tmp:
        torch.save(obj, tmp)


def load_checkpoint(path: PathLike, mmap: bool = False) -> dict:
    """torch.load a checkpoint; RunError names the file when it is missing or corrupt.
    `mmap` maps the tensors instead of reading them (for a look at its counts)."""
    import torch

    path = Path(path)
    if not path.is_file():
        raise RunError(f"{path}: no such checkpoint")
    try:
        state = torch.load(path, map_location="cpu", weights_only=False, mmap=mmap)
    except Exception as err:  # torch raises several types for corrupt files
        raise RunError(f"{path}: not a readable checkpoint ({type(err).__name__}: {err})") from None
    if not isinstance(state, dict) or "policy" not in state:
        raise RunError(f"{path}: not a pirlnav checkpoint (no 'policy' weights)")
    return state


def checkpoint_steps(path: PathLike) -> int | None:
    """The env steps a checkpoint was saved at; None when it is unreadable or holds no count.
    Memory-mapped: the weights are not read (a few ms for a 15 MB BC checkpoint)."""
    try:
        steps = load_checkpoint(path, mmap=True).get("steps")
    except RunError:
        return None
    return None if steps is None else int(steps)
