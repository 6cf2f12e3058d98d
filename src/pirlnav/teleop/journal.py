"""The teleoperation journal: every step of every human episode, appended to disk as it happens.

One JSON object a line (`journal.jsonl` beside the HD demo dataset), each flushed and fsync'd
before the server answers, so a crash or `kill -9` loses at most the step in flight:

    {"kind": "start", "attempt": A, "scene_id": ..., "episode_id": ..., "time": ...}
    {"kind": "step", "attempt": A, "t": 1, "action": 1, "position": [x, y, z], "yaw": ...}
    {"kind": "end", "attempt": A, "success": true, "steps": 37, "time": ...}
    {"kind": "abandon", "attempt": A, "reason": "...", "time": ...}

An attempt is one person's try at one episode. The journal is the source of truth: the demo
dataset is rebuilt from its ended attempts, and which episodes are recorded (never handed out
again) is read from it. An attempt with a start and no end is interrupted: when the journal is
opened again it is closed with an `abandon` line and its episode returns to the queue.
It is discarded rather than finished because a demo without its ending is not a
demonstration of the task: the person had not yet found the object or called STOP, so the
demo would teach a path with no stop, and it would not even replay as an episode (the replayed
episode does not end where the demo does, experts/replay.py).
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


class JournalError(ValueError):
    """The journal is corrupt (not only its unfinished last line); the message names the line."""


@dataclass
class Attempt:
    """One try at one episode, as the journal records it."""

    attempt: str
    scene_id: str
    episode_id: str
    actions: list[int] = field(default_factory=list)
    positions: list[list[float]] = field(default_factory=list)
    """The pose after each action."""
    yaws: list[float] = field(default_factory=list)
    status: str = "open"
    """open, ended or abandoned."""
    success: bool = False

    @property
    def key(self) -> tuple[str, str]:
        """(scene_id, episode_id): what identifies the episode across restarts."""
        return (self.scene_id, self.episode_id)

    def poses(self, start_position, start_yaw: float) -> tuple[np.ndarray, np.ndarray]:
        """(positions (T + 1, 3), yaws (T + 1,)) as experts.demos.Demo stores them."""
        pos = np.array([list(start_position), *self.positions], np.float32).reshape(-1, 3)
        return pos, np.array([start_yaw, *self.yaws], np.float32)


def _apply(attempts: dict[str, Attempt], rec: dict, where: str) -> None:
    kind, a = rec.get("kind"), rec.get("attempt")
    if kind == "start":
        if a in attempts:
            raise JournalError(f"{where}: attempt {a} starts twice")
        attempts[a] = Attempt(a, str(rec["scene_id"]), str(rec["episode_id"]))
        return
    if a not in attempts:
        raise JournalError(f"{where}: {kind} of an attempt that never started ({a})")
    att = attempts[a]
    if att.status != "open":
        raise JournalError(f"{where}: {kind} after the attempt was {att.status}")
    if kind == "step":
        if int(rec["t"]) != len(att.actions) + 1:
            raise JournalError(f"{where}: step {rec['t']} follows step {len(att.actions)}")
        att.actions.append(int(rec["action"]))
        att.positions.append([float(v) for v in rec["position"]])
        att.yaws.append(float(rec["yaw"]))
    elif kind == "end":
        if int(rec["steps"]) != len(att.actions):
            raise JournalError(f"{where}: ends after {rec['steps']} steps, recorded "
                               f"{len(att.actions)}")  # fmt: skip
        att.status, att.success = "ended", bool(rec["success"])
    elif kind == "abandon":
        att.status = "abandoned"
    else:
        raise JournalError(f"{where}: unknown record kind {kind!r}")


def read_journal(path: str | os.PathLike) -> tuple[dict[str, Attempt], int]:
    """The attempts of a journal, in order, and the byte length of its complete lines (an
    unfinished last line, a write cut by a kill, is left out)."""
    path = Path(path)
    attempts: dict[str, Attempt] = {}
    if not path.exists():
        return attempts, 0
    data = path.read_bytes()
    good = data.rfind(b"\n") + 1
    for n, line in enumerate(data[:good].splitlines(), 1):
        where = f"{path}:{n}"
        try:
            rec = json.loads(line)
            if not isinstance(rec, dict):
                raise TypeError("not an object")
            _apply(attempts, rec, where)
        except (ValueError, TypeError, KeyError) as err:
            if isinstance(err, JournalError):
                raise
            raise JournalError(f"{where}: not a journal record ({type(err).__name__}: "
                               f"{err})") from None  # fmt: skip
    return attempts, good


class Journal:
    """An open journal: reads what is there, closes interrupted attempts, then appends."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.attempts, good = read_journal(self.path)
        if self.path.exists() and self.path.stat().st_size != good:
            os.truncate(self.path, good)  # drop the step that was in flight
        self._fh = open(self.path, "ab")
        self.discarded = [a for a in self.attempts.values() if a.status == "open"]
        for att in self.discarded:
            self.append({"kind": "abandon", "attempt": att.attempt,
                         "reason": "interrupted: the server stopped mid-episode"})  # fmt: skip

    def append(self, record: dict) -> None:
        """Write one record and make it durable before returning; keeps `attempts` current."""
        record = {**record, "time": round(time.time(), 3)}
        _apply(self.attempts, record, str(self.path))
        self._fh.write(json.dumps(record, separators=(",", ":")).encode() + b"\n")
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def close(self) -> None:
        """Close the file (appending afterwards is an error)."""
        self._fh.close()
