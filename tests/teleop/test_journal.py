"""The journal: one server per dataset (its lock), a journal two servers damaged is repaired,
and a record and the attempts in memory change together or not at all."""

import json
import os

import pytest

from pirlnav.teleop.journal import Journal, JournalError, JournalLocked, read_journal


def step(a, t, action=1):
    return {
        "kind": "step",
        "attempt": a,
        "t": t,
        "action": action,
        "position": [0, 0, t],
        "yaw": 0.0,
    }


def start(a, episode):
    return {
        "kind": "start",
        "attempt": a,
        "scene_id": "embedded/v2/S-000001",
        "episode_id": episode,
    }


def test_one_journal_one_holder(tmp_path):
    path = tmp_path / "journal.jsonl"
    first = Journal(path)
    held = rf"in use by another pirlnav teleop \(pid {os.getpid()} on "
    with pytest.raises(JournalLocked, match=held):
        Journal(path)
    first.append(start("a", "1"))
    first.close()
    again = Journal(path)  # released on close: the next one opens it
    assert [x.status for x in again.attempts.values()] == ["abandoned"]
    again.close()


def test_a_journal_two_servers_wrote_is_repaired(tmp_path):
    """The issue's case: server 2's restart abandons server 1's live attempt, server 1 goes on
    and ends it, then a restart abandons it again; both servers recorded episode 2."""
    path = tmp_path / "journal.jsonl"
    records = [
        start("A", "1"),
        step("A", 1),
        start("B", "3"),
        {"kind": "abandon", "attempt": "A"},
        {"kind": "abandon", "attempt": "B"},
        step("A", 2),
        {"kind": "end", "attempt": "A", "success": True, "steps": 2},
        {"kind": "abandon", "attempt": "A"},
        start("C", "2"),
        {"kind": "end", "attempt": "C", "success": True, "steps": 0},
        start("D", "2"),
        step("D", 1),
        {"kind": "end", "attempt": "D", "success": False, "steps": 1},
    ]
    damaged = "".join(json.dumps(r) + "\n" for r in records)
    path.write_text(damaged)
    with pytest.raises(JournalError, match=r"jsonl:6: step after the attempt was abandoned"):
        read_journal(path)
    j = Journal(path)
    notes = "\n".join(j.repaired)
    assert "journal.jsonl:4: an abandon of attempt A, which went on" in notes
    assert "journal.jsonl:8: abandon after the attempt was ended" in notes
    assert "journal.jsonl:13: episode 2 of embedded/v2/S-000001 was already recorded" in notes
    a, b, c, d = (j.attempts[k] for k in "ABCD")
    assert (a.status, a.success, a.actions) == ("ended", True, [1, 1])  # the person's steps
    assert b.status == "abandoned" and c.status == "ended"
    assert d.status == "abandoned"  # its end was dropped; then closed as interrupted
    j.close()
    backups = list(tmp_path.glob("journal.jsonl.damaged-*"))
    assert len(backups) == 1 and backups[0].read_text() == damaged  # the original, kept
    read_journal(path)  # readable again, strictly
    assert Journal(path).repaired == []  # and nothing more to repair


def test_a_failed_write_changes_neither_disk_nor_memory(tmp_path, monkeypatch):
    path = tmp_path / "journal.jsonl"
    j = Journal(path)
    j.append(start("a", "1"))
    j.append(step("a", 1))
    size = path.stat().st_size
    with monkeypatch.context() as m:

        def full(fd):
            raise OSError(28, "No space left on device")

        m.setattr(os, "fsync", full)
        with pytest.raises(OSError, match="No space"):
            j.append(step("a", 2))
    assert path.stat().st_size == size and j.attempts["a"].actions == [1]
    with pytest.raises(JournalError, match="follows step 1"):  # refused before any write
        j.append(step("a", 5))
    assert path.stat().st_size == size
    j.append(step("a", 2, action=3))  # the journal goes on where it was
    j.close()
    attempts, _ = read_journal(path)
    assert attempts["a"].actions == [1, 3]
