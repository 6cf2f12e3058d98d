"""Teleoperation sessions: who drives which episode, each step journaled, each end recorded.

A session is one person at one page. It is handed the next episode that is neither recorded
nor held by another session (dataset order), so several people never get the same one; the
journal says which are recorded, so a restart does not hand them out again. An episode left
unfinished (the session ended, expired, or the server stopped) is abandoned in the journal
and goes back to the queue. With `practice` nothing is journaled or recorded and episodes
are handed out round the dataset.

All methods take one lock: the server calls them from worker threads.
"""

from __future__ import annotations

import os
import secrets
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from pirlnav.sim.agent import ACTION_NAMES
from pirlnav.sim.house import House
from pirlnav.task.dataset import EpisodeDataset
from pirlnav.task.episodes import parse_scene, parse_scene_id
from pirlnav.teleop.episode import TeleopEpisode
from pirlnav.teleop.journal import Journal, JournalError
from pirlnav.teleop.record import Recorder


class TeleopError(Exception):
    """A request the sessions refuse: an HTTP status and a one-line reason."""

    def __init__(self, status: int, message: str):
        super().__init__(message)
        self.status, self.message = status, message


@dataclass
class Session:
    """One person's page: the episode they drive and its journal attempt."""

    id: str
    index: int
    episode: TeleopEpisode
    attempt: str | None
    last_seen: float


def parse_action(value) -> int:
    """An action id from a name (ASCII, any case: not "ſtop", which str.upper() makes STOP)
    or an id; TeleopError 400 otherwise."""
    if isinstance(value, str) and value.isascii() and value.upper() in ACTION_NAMES:
        return ACTION_NAMES.index(value.upper())
    if isinstance(value, int) and not isinstance(value, bool) and 0 <= value < len(ACTION_NAMES):
        return value
    shown = repr(value)[:40]
    raise TeleopError(
        400,
        f"unknown action {shown}; known: {', '.join(ACTION_NAMES)} or 0..{len(ACTION_NAMES) - 1}",
    )


class Teleop:
    """The sessions over one episode dataset, recording into one HD demo folder."""

    def __init__(
        self,
        episodes: EpisodeDataset,
        houses_dir: str | os.PathLike,
        folder: str | os.PathLike,
        split: str,
        resolution: int = 256,
        practice: bool = False,
        session_timeout: float = 1800.0,
        clock=time.monotonic,
        extra: dict | None = None,
    ):
        self.episodes, self.houses_dir = episodes, Path(houses_dir)
        self.resolution, self.practice, self.timeout = resolution, practice, session_timeout
        self.clock = clock
        self.keys = [(e.scene_id, e.episode_id) for e in episodes.episodes]
        if len(set(self.keys)) != len(self.keys):
            raise ValueError("the episodes repeat a (scene_id, episode_id): each needs its own")
        for scene in dict.fromkeys(k[0] for k in self.keys):
            parse_scene_id(scene)  # only embedded houses
        self.lock = threading.Lock()
        self.sessions: dict[str, Session] = {}
        self.expired: set[str] = set()
        self.held: dict[int, str] = {}
        self.houses: dict[str, House] = {}
        self.journal = self.recorder = None
        self._practice_next = 0
        self.repaired: list[str] = []
        """What repairing a damaged journal dropped (journal.repair_journal)."""
        if not practice:
            folder = Path(folder)
            self.journal = Journal(folder / "journal.jsonl")  # locked until close()
            try:
                self.repaired = self.journal.repaired
                index = set(self.keys)
                for att in self.journal.attempts.values():
                    if att.key not in index:
                        raise JournalError(
                            f"{self.journal.path}: records episode "
                            f"{att.episode_id} of {att.scene_id}, which the "
                            "episodes given do not have; give the episodes it "
                            "was made with"
                        )
                self.recorder = Recorder(
                    folder,
                    split,
                    episodes,
                    {"resolution": resolution, "keep_failed": True, **(extra or {})},
                )
                self.recorder.rebuild(list(self.journal.attempts.values()))
            except BaseException:
                self.journal.close()
                raise

    # -- episodes -----------------------------------------------------------------------------
    def recorded(self) -> set[int]:
        """Indices of the episodes with an ended attempt."""
        if self.journal is None:
            return set()
        done = {a.key for a in self.journal.attempts.values() if a.status == "ended"}
        return {i for i, k in enumerate(self.keys) if k in done}

    def _house(self, scene: str) -> House:
        if scene not in self.houses:
            from pirlnav.sim.generate import load_or_generate

            preset, seed, version = parse_scene(scene)
            self.houses[scene] = load_or_generate(self.houses_dir, preset, seed, version=version)
        return self.houses[scene]

    def _take(self) -> int:
        n = len(self.keys)
        if self.practice:
            for k in range(n):
                i = (self._practice_next + k) % n
                if i not in self.held:
                    self._practice_next = i + 1
                    return i
            raise TeleopError(409, "every episode is in use by another session")
        recorded = self.recorded()
        for i in range(n):
            if i not in recorded and i not in self.held:
                return i
        raise TeleopError(
            409,
            f"no episode left: {len(recorded)} of {n} are recorded and the "
            "rest are being driven; start the server with more --episodes",
        )

    def _start(self, session_id: str) -> Session:
        i = self._take()
        ep = self.episodes.episodes[i]
        run = TeleopEpisode(
            ep, self.episodes.goals_of(ep), self._house(ep.scene_id), self.resolution
        )
        attempt = None
        if self.journal is not None:
            attempt = secrets.token_hex(8)
            self.journal.append(
                {
                    "kind": "start",
                    "attempt": attempt,
                    "scene_id": ep.scene_id,
                    "episode_id": ep.episode_id,
                }
            )
        self.held[i] = session_id
        return Session(session_id, i, run, attempt, self.clock())

    def _release(self, s: Session, reason: str) -> None:
        """Let go of a session's episode; an unfinished one is abandoned in the journal."""
        if self.held.get(s.index) == s.id:
            del self.held[s.index]
        if self.journal is not None and not s.episode.done:
            self.journal.append({"kind": "abandon", "attempt": s.attempt, "reason": reason})

    def _expire(self) -> None:
        now = self.clock()
        for s in [s for s in self.sessions.values() if now - s.last_seen > self.timeout]:
            self._release(s, f"session expired after {self.timeout:.0f} s idle")
            del self.sessions[s.id]
            self.expired.add(s.id)

    def _session(self, session_id: str) -> Session:
        self._expire()
        s = self.sessions.get(session_id)
        if s is None:
            if session_id in self.expired:
                raise TeleopError(
                    410, f"session expired after {self.timeout:.0f} s idle; create a new one"
                )
            raise TeleopError(404, "unknown session")
        s.last_seen = self.clock()
        return s

    def _describe(self, s: Session) -> dict:
        ep = s.episode.episode
        out = {
            "session": s.id,
            "episode_id": ep.episode_id,
            "scene_id": ep.scene_id,
            "category": ep.object_category,
            "instruction": f"Find a {ep.object_category.replace('_', ' ')}",
            "step": 0,
            "max_steps": s.episode.max_steps,
            "done": False,
            "practice": self.practice,
            "frame": s.episode.frame(),
        }
        if self.practice:
            out.update(
                map=s.episode.practice_map(), position=s.episode.position, yaw=float(ep.start_yaw)
            )
        return out

    # -- the API ------------------------------------------------------------------------------
    def create(self) -> dict:
        """A new session on the next episode."""
        with self.lock:
            self._expire()
            s = self._start(secrets.token_urlsafe(16))
            self.sessions[s.id] = s
            return self._describe(s)

    def act(self, session_id: str, action) -> dict:
        """One action of a session's episode: the new frame (None once it ended), step, done,
        success."""
        a = parse_action(action)
        with self.lock:
            start = time.perf_counter()
            s = self._session(session_id)
            run = s.episode
            if run.done:
                raise TeleopError(409, "the episode has ended: ask for the next one")
            r = run.step(a)
            if self.journal is not None:
                self._journal_step(s, a, r)
            if r["done"]:
                self.held.pop(s.index, None)
                if self.recorder is not None:
                    self._record(run.episode.scene_id)
            out = {
                "action": ACTION_NAMES[a],
                "step": run.steps,
                "done": r["done"],
                "success": r["success"],
                "frame": None if r["done"] else run.frame(),
            }
            if r["done"]:
                out["spl"] = r["spl"]
            if self.practice:
                out.update(position=r["position"], yaw=r["yaw"], storey=run.storey())
            out["server_ms"] = round(1000 * (time.perf_counter() - start), 2)
            return out

    def _journal_step(self, s: Session, action: int, r: dict) -> None:
        """Journal a step (and the end, when it ended the episode). If the journal cannot be
        written (disk full, say), the episode cannot be kept: the session ends and the episode
        is offered again (TeleopError 503)."""
        run = s.episode
        try:
            self.journal.append(
                {
                    "kind": "step",
                    "attempt": s.attempt,
                    "t": run.steps,
                    "action": action,
                    "position": r["position"],
                    "yaw": r["yaw"],
                }
            )
            if r["done"]:
                self.journal.append(
                    {
                        "kind": "end",
                        "attempt": s.attempt,
                        "success": r["success"],
                        "steps": run.steps,
                    }
                )
        except OSError as err:
            self.held.pop(s.index, None)
            del self.sessions[s.id]
            try:  # best effort: the attempt is abandoned at the next start otherwise
                self.journal.append(
                    {
                        "kind": "abandon",
                        "attempt": s.attempt,
                        "reason": f"the journal could not be written: {err}",
                    }
                )
            except OSError:
                pass
            raise TeleopError(
                503,
                f"the journal could not be written ({err}): this step (or "
                "the episode's end) was not recorded, so the episode is lost "
                "and will be offered again; start a new session",
            ) from None

    def _record(self, scene: str) -> None:
        """Write an ended episode's house into the demo dataset. The journal already holds
        the episode, so a failed write loses nothing: it is retried at the next episode's end
        and at the next start (TeleopError 503 saying so)."""
        try:
            self.recorder.write(list(self.journal.attempts.values()), {scene})
        except OSError as err:
            raise TeleopError(
                503,
                f"the episode is recorded in the journal, but the demo "
                f"dataset could not be written ({err}); it is written at the "
                "next episode's end or when the server restarts: start the "
                "next episode",
            ) from None

    def next(self, session_id: str) -> dict:
        """The session's next episode, once its current one has ended."""
        with self.lock:
            s = self._session(session_id)
            if not s.episode.done:
                raise TeleopError(409, "the episode is still going: finish it (STOP) first")
            new = self._start(s.id)
            self.sessions[s.id] = new
            return self._describe(new)

    def end(self, session_id: str) -> dict:
        """End a session; its unfinished episode is abandoned and offered again."""
        with self.lock:
            s = self._session(session_id)
            self._release(s, "session ended by the client")
            del self.sessions[s.id]
            return {"session": s.id, "ended": True}

    def info(self) -> dict:
        """What the server serves: actions, resolution, how many episodes are left."""
        with self.lock:
            self._expire()
            rec = len(self.recorded())
            return {
                "actions": list(ACTION_NAMES),
                "resolution": self.resolution,
                "practice": self.practice,
                "episodes": len(self.keys),
                "recorded": rec,
                "in_progress": len(self.held),
                "sessions": len(self.sessions),
            }

    def warm_up(self) -> None:
        """Compile the simulator's kernels (level and tilted views) before the first person
        waits for them; nothing is journaled."""
        ep = self.episodes.episodes[0]
        run = TeleopEpisode(
            ep, self.episodes.goals_of(ep), self._house(ep.scene_id), self.resolution
        )
        for a in (5, 4, 2, 3, 1):  # look down, up, turns, forward
            run.step(a)
            run.frame()

    def close(self) -> None:
        """Close the journal (sessions still open are abandoned at the next start)."""
        if self.journal is not None:
            self.journal.close()
