"""Shared fixtures: small hand-built houses with known geometry and their episodes."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from pirlnav.config import EpisodeConfig, SimConfig, TaskConfig
from pirlnav.sim.handmade import handmade_house
from pirlnav.sim.navmesh import build_navgrid
from pirlnav.task.dataset import EpisodeDataset, goal_key
from pirlnav.task.episodes import house_episodes

# A 6 m x 8 m room: bed against the far (-z) wall, a chair in the +x +z corner.
ROOM_BOXES = [
    ("bed", -1.0, 0.0, -4.0, 1.0, 0.5, -2.0),
    ("chair", 2.0, 0.0, 2.0, 2.5, 0.9, 2.5),
]


@pytest.fixture
def bad(capsys):
    """`bad(argv, match)`: `pirlnav ARGV` exits 2 with one line on stderr containing `match`
    (the project's rule for bad input); returns that line."""
    from pirlnav.cli import main

    def check(argv, match: str) -> str:
        with pytest.raises(SystemExit) as exc:
            main(list(argv))
        err = capsys.readouterr().err.strip()
        assert exc.value.code == 2 and len(err.splitlines()) == 1 and match in err, err
        return err

    return check


@pytest.fixture(scope="session")
def room():
    """The hand-built test room."""
    return handmade_house(6.0, 8.0, ROOM_BOXES)


@pytest.fixture(scope="session")
def room_nav(room):
    """Its navigation grid."""
    return build_navgrid(room)


@pytest.fixture(scope="session")
def room_dataset(room, room_nav):
    """Ten episodes in the test room."""
    eps, goals = house_episodes(
        room, room_nav, SimConfig(), TaskConfig(), EpisodeConfig(episodes_per_house=10)
    )
    return EpisodeDataset(eps, {goal_key(eps[0].scene_id, c): g for c, g in goals.items()})


def rng(seed=0):
    """A seeded generator."""
    return np.random.default_rng(seed)


SRC = str(Path(__file__).resolve().parents[1] / "src")


def _kill_after_checkpoint(args: list[str], checkpoint: Path, timeout: float = 120.0) -> None:
    """Start `python -m pirlnav.cli ARGS`, wait for `checkpoint`, let it run a moment, kill it."""
    env = {**os.environ, "PYTHONPATH": SRC}
    proc = subprocess.Popen(
        [sys.executable, "-m", "pirlnav.cli", *args],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.time() + timeout
        while not checkpoint.exists() and time.time() < deadline:
            time.sleep(0.2)
        time.sleep(1.0)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait()


@pytest.fixture
def kill_after_checkpoint():
    """Run `python -m pirlnav.cli ARGS` in a subprocess and SIGKILL it once `checkpoint` exists
    (tests of --resume after a real kill)."""
    return _kill_after_checkpoint
