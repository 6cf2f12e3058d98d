"""`pirlnav teleop` as a process, killed with SIGKILL mid-episode: the journal keeps every
answered step, a second server meanwhile is refused, and the restarted server (the lock went
with the killed process) discards the interrupted episode and offers it again."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from teleop_helpers import http

from pirlnav.cli import main
from pirlnav.experts.demos import load_demos
from pirlnav.teleop.journal import read_journal

SRC = str(Path(__file__).resolve().parents[2] / "src")


def start(data, folder):
    """The server on a free port; (process, base URL) once it listens."""
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "pirlnav.cli",
            "teleop",
            "--port",
            "0",
            "--resolution",
            "32",
            "--data-dir",
            str(data),
            "--episodes",
            str(folder),
        ],
        env={**os.environ, "PYTHONPATH": SRC},
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if "http://" in line:
            return proc, line.split()[2].rstrip("/")
        if not line and proc.poll() is not None:
            break
    proc.kill()
    raise AssertionError(f"the server did not start: {proc.stdout.read()}")


def test_kill_mid_episode(teleop_data, tmp_path, capsys):
    import shutil

    src, folder, actions = teleop_data
    shutil.copytree(src / "houses", tmp_path / "houses")
    journal = tmp_path / "demos" / "v2" / "hd" / "S" / "train" / "journal.jsonl"
    proc, url = start(tmp_path, folder)
    try:
        done = http("POST", f"{url}/api/sessions")[1]
        for a in actions:  # one episode recorded
            http("POST", f"{url}/api/sessions/{done['session']}/action", {"action": a})
        cut = http("POST", f"{url}/api/sessions")[1]
        for a in ("TURN_LEFT", "MOVE_FORWARD", "LOOK_DOWN"):
            status, _ = http("POST", f"{url}/api/sessions/{cut['session']}/action", {"action": a})
            assert status == 200
        # A second server on the same dataset is refused, naming the first; nothing changes.
        before = journal.read_bytes()
        with pytest.raises(SystemExit) as exc:
            main(["teleop", "--port", "0", "--data-dir", str(tmp_path), "--episodes", str(folder)])
        err = capsys.readouterr().err.strip()
        assert exc.value.code == 2 and len(err.splitlines()) == 1
        assert f"in use by another pirlnav teleop (pid {proc.pid} " in err, err
        assert journal.read_bytes() == before
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    attempts, _ = read_journal(journal)
    first, second = attempts.values()
    assert first.status == "ended" and first.success and len(first.actions) == len(actions)
    assert second.status == "open" and second.actions == [2, 1, 5]  # every answered step
    assert second.episode_id == cut["episode_id"]
    proc, url = start(tmp_path, folder)
    try:
        again = http("POST", f"{url}/api/sessions")[1]
        assert again["episode_id"] == cut["episode_id"]  # discarded, so offered again
        assert again["episode_id"] != done["episode_id"]  # recorded, never again
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(30)
    attempts, _ = read_journal(journal)
    assert [a.status for a in attempts.values()][:2] == ["ended", "abandoned"]
    demos = load_demos(journal.parent)
    assert len(demos) == 1 and demos.episodes.episodes[0].episode_id == done["episode_id"]
