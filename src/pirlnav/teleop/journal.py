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

One server per journal: an open Journal holds an exclusive lock (flock) on
`journal.jsonl.lock`, which names its holder (pid, host, since when). The kernel releases the
lock with its process, so a crashed or killed server never leaves a stale lock behind; a second
server is refused with the holder's name. A record and the attempts in memory change together
or not at all: a record is checked first, then written and fsync'd (a failed write is cut back
off the file), and only then applied in memory.

A journal damaged by two servers writing at once (before the lock existed) is repaired when
it is opened (`repair_journal`): the original is kept beside it, and the lines that cannot be
applied are dropped, each named.
"""

from __future__ import annotations

import fcntl
import json
import math
import os
import shutil
import socket
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pirlnav.atomic import write_bytes_atomic


class JournalError(ValueError):
    """The journal is corrupt (not only its unfinished last line); the message names the line."""


class JournalLocked(JournalError):
    """Another server holds the journal; the message names it."""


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


def _check(attempts: dict[str, Attempt], rec: dict, where: str) -> None:
    """JournalError (naming `where`) unless `rec` can follow the attempts as they stand;
    KeyError / TypeError / ValueError for a record missing or mistyping a field."""
    kind, a = rec.get("kind"), rec.get("attempt")
    if not isinstance(a, str):
        raise JournalError(f"{where}: {kind} without an attempt id")
    if kind == "start":
        if a in attempts:
            raise JournalError(f"{where}: attempt {a} starts twice")
        for key in ("scene_id", "episode_id"):
            if key not in rec:
                raise KeyError(key)
        return
    if a not in attempts:
        raise JournalError(f"{where}: {kind} of an attempt that never started ({a})")
    att = attempts[a]
    if att.status != "open":
        raise JournalError(f"{where}: {kind} after the attempt was {att.status}")
    if kind == "step":
        if int(rec["t"]) != len(att.actions) + 1:
            raise JournalError(f"{where}: step {rec['t']} follows step {len(att.actions)}")
        action, yaw = int(rec["action"]), float(rec["yaw"])
        position = [float(v) for v in rec["position"]]
        if len(position) != 3 or not 0 <= action < 256 or math.isnan(yaw):
            raise JournalError(
                f"{where}: not a step (action {action}, position {position}, yaw {yaw})"
            )
    elif kind == "end":
        if int(rec["steps"]) != len(att.actions):
            raise JournalError(
                f"{where}: ends after {rec['steps']} steps, recorded {len(att.actions)}"
            )
        for other in attempts.values():
            if other.status == "ended" and other.key == att.key:
                raise JournalError(
                    f"{where}: episode {att.episode_id} of {att.scene_id} "
                    f"was already recorded (attempt {other.attempt})"
                )
    elif kind != "abandon":
        raise JournalError(f"{where}: unknown record kind {kind!r}")


def _commit(attempts: dict[str, Attempt], rec: dict) -> None:
    """Apply a record that passed _check."""
    kind, a = rec["kind"], rec["attempt"]
    if kind == "start":
        attempts[a] = Attempt(a, str(rec["scene_id"]), str(rec["episode_id"]))
        return
    att = attempts[a]
    if kind == "step":
        att.actions.append(int(rec["action"]))
        att.positions.append([float(v) for v in rec["position"]])
        att.yaws.append(float(rec["yaw"]))
    elif kind == "end":
        att.status, att.success = "ended", bool(rec["success"])
    else:
        att.status = "abandoned"


def _parse(line: bytes, attempts: dict[str, Attempt], where: str) -> dict:
    """The record of one line, checked against the attempts so far; JournalError otherwise."""
    try:
        rec = json.loads(line)
        if not isinstance(rec, dict):
            raise TypeError("not an object")
        _check(attempts, rec, where)
    except (ValueError, TypeError, KeyError, RecursionError) as err:
        if isinstance(err, JournalError):
            raise
        raise JournalError(f"{where}: not a journal record ({type(err).__name__}: {err})") from None
    return rec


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
        _commit(attempts, _parse(line, attempts, f"{path}:{n}"))
    return attempts, good


def repair_journal(path: str | os.PathLike) -> list[str]:
    """Make a damaged journal readable again; one note per dropped line (none: it was fine).

    Each complete line is applied in order; a line that cannot be is dropped, except that a
    step or end of an attempt that an `abandon` had closed reopens it and drops that abandon
    instead (another server wrote it into a live episode: the person went on, and the steps
    are theirs). A second `end` of an episode already recorded is dropped, so the first
    recording stands. The original is kept as journal.jsonl.damaged-TIME beside it."""
    path = Path(path)
    data = path.read_bytes()
    good = data.rfind(b"\n") + 1
    attempts: dict[str, Attempt] = {}
    kept: dict[int, bytes] = {}
    closed_by: dict[str, int] = {}  # attempt -> the line of the abandon that closed it
    notes = []
    for n, line in enumerate(data[:good].splitlines(), 1):
        where = f"{path.name}:{n}"
        try:
            rec = _parse(line, attempts, where)
        except JournalError as err:
            att = attempts.get(_attempt_of(line))
            if att is None or att.status != "abandoned" or att.attempt not in closed_by:
                notes.append(f"dropped {err}")
                continue
            att.status = "open"  # try it with the abandon undone
            try:
                rec = _parse(line, attempts, where)
            except JournalError:
                att.status = "abandoned"
                notes.append(f"dropped {err}")
                continue
            k = closed_by.pop(att.attempt)
            del kept[k]
            notes.append(
                f"dropped {path.name}:{k}: an abandon of attempt {att.attempt}, "
                "which went on (another server's)"
            )
        _commit(attempts, rec)
        if rec["kind"] == "abandon":
            closed_by[rec["attempt"]] = n
        kept[n] = line
    if notes:
        backup = path.with_name(f"{path.name}.damaged-{time.strftime('%Y%m%d-%H%M%S')}")
        shutil.copy2(path, backup)
        write_bytes_atomic(path, b"".join(line + b"\n" for line in kept.values()))
        notes.append(f"the original is kept as {backup}")
    return notes


def _attempt_of(line: bytes):
    try:
        rec = json.loads(line)
    except (ValueError, RecursionError):
        return None
    attempt = rec.get("attempt") if isinstance(rec, dict) else None
    return attempt if isinstance(attempt, str) else None


def lock_journal(path: Path):
    """The open lock file of the journal at `path`, locked for this process (see the module
    docstring); JournalLocked naming the holder when another has it."""
    lock = path.with_name(path.name + ".lock")
    fh = open(lock, "a+")  # noqa: SIM115 (held open: the lock lasts as long as the file)
    try:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        fh.seek(0)
        holder = fh.read().strip() or "holder unknown"
        fh.close()
        raise JournalLocked(
            f"{path}: in use by another pirlnav teleop ({holder}); one "
            "server per dataset: stop that one, or record into another "
            "--data-dir"
        ) from None
    except OSError as err:  # e.g. a file system without locks
        fh.close()
        raise JournalError(
            f"{lock}: cannot be locked ({err.strerror or err}); record into a "
            "--data-dir on a local disk"
        ) from None
    fh.seek(0)
    fh.truncate()
    fh.write(
        f"pid {os.getpid()} on {socket.gethostname()} since {time.strftime('%Y-%m-%d %H:%M:%S')}\n"
    )
    fh.flush()
    return fh


class Journal:
    """An open journal: locks it, reads what is there (repairing it if damaged), closes
    interrupted attempts, then appends. `repaired` holds the repair's notes (empty: none)."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._lock = lock_journal(self.path)
        self._fd = None
        try:
            self.repaired: list[str] = []
            try:
                self.attempts, good = read_journal(self.path)
            except JournalError:
                self.repaired = repair_journal(self.path)
                self.attempts, good = read_journal(self.path)
            if self.path.exists() and self.path.stat().st_size != good:
                os.truncate(self.path, good)  # drop the step that was in flight
            self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o666)
            self.discarded = [a for a in self.attempts.values() if a.status == "open"]
            for att in self.discarded:
                self.append(
                    {
                        "kind": "abandon",
                        "attempt": att.attempt,
                        "reason": "interrupted: the server stopped mid-episode",
                    }
                )
        except BaseException:
            self.close()
            raise

    def append(self, record: dict) -> None:
        """Write one record and make it durable, then apply it to `attempts`. JournalError
        (nothing written) if it cannot follow; OSError (the file cut back to what it was,
        `attempts` unchanged) if the write fails."""
        record = {**record, "time": round(time.time(), 3)}
        _check(self.attempts, record, str(self.path))
        line = json.dumps(record, separators=(",", ":")).encode() + b"\n"
        size = os.fstat(self._fd).st_size
        try:
            done = 0
            while done < len(line):
                done += os.write(self._fd, line[done:])
            os.fsync(self._fd)
        except OSError:
            try:
                os.ftruncate(self._fd, size)
            except OSError:
                pass  # read_journal drops an unfinished last line anyway
            raise
        _commit(self.attempts, record)

    def close(self) -> None:
        """Close the file and release the lock (appending afterwards is an error)."""
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None
        if not self._lock.closed:
            self._lock.close()
