"""The teleop JSON API over a real server: a recorded episode replays exactly, episode
assignment, bad input, the token off loopback, the journal's recovery."""

import json
import shutil

import numpy as np
import pytest
from teleop_helpers import http, make_teleop, running

from pirlnav.cli import main
from pirlnav.config import EnvConfig
from pirlnav.experts.demos import Demo, demo_to_json, load_demos
from pirlnav.experts.replay import verify_replay
from pirlnav.task.dataset import episode_from_json
from pirlnav.task.env import load_houses
from pirlnav.teleop.journal import Journal, JournalError, read_journal
from pirlnav.teleop.server import MAX_BODY, is_loopback, listen
from pirlnav.teleop.sessions import TeleopError, parse_action


@pytest.fixture
def data(teleop_data, tmp_path):
    """A fresh data dir per test (houses shared by a copy), the episodes and SP actions."""
    src, folder, actions = teleop_data
    shutil.copytree(src / "houses", tmp_path / "houses")
    return tmp_path, folder, actions


def drive(url, sid, actions):
    out = []
    for a in actions:
        status, r = http("POST", f"{url}/api/sessions/{sid}/action", {"action": a})
        assert status == 200, r
        out.append(r)
    return out


def test_recorded_demo_replays_exactly(data):
    root, folder, actions = data
    teleop = make_teleop(root, folder)
    with running(teleop) as url:
        status, s = http("POST", f"{url}/api/sessions")
        assert status == 200 and s["step"] == 0 and s["frame"].startswith("data:image/png;")
        assert s["instruction"] == f"Find a {s['category'].replace('_', ' ')}"
        steps = drive(url, s["session"], actions)
    assert [r["step"] for r in steps] == list(range(1, len(actions) + 1))
    assert [r["done"] for r in steps] == [False] * (len(actions) - 1) + [True]
    assert steps[-1]["success"] and steps[-1]["frame"] is None
    assert all(r["frame"].startswith("data:image/png;") for r in steps[:-1])
    demos = load_demos(root / "demos" / "v2" / "hd" / "S" / "train")
    assert len(demos) == 1 and demos.meta["source"] == "hd" and bool(demos.success[0])
    assert demos.meta["steps"] == len(actions) and demos.meta["attempted_episodes"] == 1
    assert demos.episodes.episodes[0].episode_id == s["episode_id"]
    names = ["STOP", "MOVE_FORWARD", "TURN_LEFT", "TURN_RIGHT", "LOOK_UP", "LOOK_DOWN"]
    assert [names[a] for a in demos.actions] == actions
    # The simulator replays the actions to the recorded poses and to success.
    houses = load_houses(demos.episodes, root / "houses")
    assert verify_replay(demos, houses, EnvConfig(num_envs=1)) == 1
    # A tampered pose is caught: the check can fail.
    demos.positions[3] += 0.5
    with pytest.raises(ValueError, match="differ"):
        verify_replay(demos, houses, EnvConfig(num_envs=1))


def test_hd_demos_pass_every_check_the_other_sources_pass(data, capsys, tmp_path):
    root, folder, actions = data
    teleop = make_teleop(root, folder)
    with running(teleop) as url:
        sid = http("POST", f"{url}/api/sessions")[1]["session"]
        assert drive(url, sid, actions)[-1]["success"]  # a successful demo
        nxt = http("POST", f"{url}/api/sessions/{sid}/next")[1]
        assert not drive(url, nxt["session"], ["TURN_LEFT", "STOP"])[-1]["success"]  # a failed one
    teleop.close()
    hd = root / "demos" / "v2" / "hd" / "S" / "train"
    main(["demos", "check", str(hd)])
    assert "agree on all 2 demos" in capsys.readouterr().out
    main(["demos", "stats", str(hd)])
    out = capsys.readouterr().out
    assert "2 hd demos of train" in out and "expert success 50.0% of 2 episodes" in out
    demos = load_demos(hd)
    assert [bool(x) for x in demos.success] == [True, False]
    houses = load_houses(demos.episodes, root / "houses")
    assert verify_replay(demos, houses, EnvConfig(num_envs=1)) == 2  # to the recorded poses
    main(
        [
            "show",
            str(hd),
            "--data-dir",
            str(root),
            "--resolution",
            "16",
            "--out",
            str(tmp_path / "hd.png"),
        ]
    )
    assert (tmp_path / "hd.png").stat().st_size > 0
    main(
        [
            "bc",
            "--demos",
            str(hd),
            "--data-dir",
            str(root),
            "--steps",
            "128",
            "--envs",
            "2",
            "--max-updates",
            "1",
        ]
    )
    assert "bc: 128 steps" in capsys.readouterr().out
    assert (root / "runs" / "bc-hd-tiny" / "checkpoints" / "last.pt").is_file()


def test_successful_hd_content_says_so():
    """The content file itself carries info.success (read_shard of a file with our block
    reads a missing one as a failure: the bug `demos check` caught)."""
    ep = episode_from_json(
        {
            "episode_id": "1",
            "scene_id": "embedded/v2/S-000001",
            "start_position": [0, 0, 0],
            "start_rotation": [0, 0, 0, 1],
            "object_category": "bed",
            "info": {"geodesic_distance": 2.0},
        }
    )
    demo = Demo(
        ep, np.array([1, 0], np.uint8), np.zeros((3, 3), np.float32), np.zeros(3, np.float32), True
    )
    assert demo_to_json(demo)["info"]["success"] is True
    assert "success" not in demo_to_json(demo, ours=False)["info"]  # Habitat-Web's: as read
    demo.success = False
    assert demo_to_json(demo, ours=False)["info"]["success"] is False


def test_sessions_never_share_an_episode_and_restarts_skip_recorded(data):
    root, folder, actions = data
    teleop = make_teleop(root, folder)
    with running(teleop) as url:
        a = http("POST", f"{url}/api/sessions")[1]
        b = http("POST", f"{url}/api/sessions")[1]
        assert a["episode_id"] != b["episode_id"]
        drive(url, a["session"], actions)  # a records episode 0
        drive(url, b["session"], ["TURN_LEFT"])  # b is mid-episode
        status, nxt = http("POST", f"{url}/api/sessions/{b['session']}/next")
        assert status == 409 and "still going" in nxt["error"]
        status, c = http("POST", f"{url}/api/sessions/{a['session']}/next")
        assert status == 200 and c["episode_id"] not in (a["episode_id"], b["episode_id"])
        status, _ = http("DELETE", f"{url}/api/sessions/{b['session']}")
        assert status == 200  # b's episode is abandoned and offered again
        d = http("POST", f"{url}/api/sessions")[1]
        assert d["episode_id"] == b["episode_id"]
    teleop.close()
    again = make_teleop(root, folder)  # a restart: episode 0 stays recorded
    with running(again) as url:
        ids = [http("POST", f"{url}/api/sessions")[1]["episode_id"] for _ in range(5)]
        assert a["episode_id"] not in ids and len(set(ids)) == 5
        status, r = http("POST", f"{url}/api/sessions")
        assert status == 409 and "no episode left" in r["error"]
    attempts, _ = read_journal(root / "demos" / "v2" / "hd" / "S" / "train" / "journal.jsonl")
    status = [x.status for x in attempts.values()]
    # a, b (ended by the client), c and d (open at the restart), then 5 more, still open
    assert status[:4] == ["ended", "abandoned", "abandoned", "abandoned"]


def test_simultaneous_sessions_get_distinct_episodes(data):
    from concurrent.futures import ThreadPoolExecutor

    root, folder, _ = data
    with running(make_teleop(root, folder)) as url, ThreadPoolExecutor(6) as pool:
        got = list(pool.map(lambda _: http("POST", f"{url}/api/sessions"), range(6)))
    assert all(status == 200 for status, _ in got)
    assert len({r["episode_id"] for _, r in got}) == 6


def test_bad_requests_are_one_line_4xx_and_the_server_goes_on(data):
    root, folder, _ = data
    clock = [0.0]
    teleop = make_teleop(root, folder, session_timeout=60.0, clock=lambda: clock[0])
    with running(teleop) as url:
        first = http("POST", f"{url}/api/sessions")[1]
        sid = first["session"]
        act = f"{url}/api/sessions/{sid}/action"
        cases = [
            (http("POST", act, {"action": "JUMP"}), 400, "unknown action"),
            (http("POST", act, {"action": 6}), 400, "unknown action"),
            (http("POST", act, {"action": True}), 400, "unknown action"),
            (http("POST", act, {"move": 1}), 400, 'missing "action"'),
            (http("POST", act, raw=b"{not json"), 400, "not valid JSON"),
            (http("POST", act, raw=b"[1, 2]"), 400, "JSON object"),
            (http("POST", act, raw=b"\xff\xfe"), 400, "not valid JSON"),
            (http("POST", act, raw=b"[" * 4000), 400, "nested too deeply"),
            (
                http("POST", act, raw=b'{"action": ' + b"[" * 2000 + b"]" * 2000 + b"}"),
                400,
                "nested too deeply",
            ),
            (http("POST", act, {"action": "\u017ftop"}), 400, "unknown action"),
            (http("POST", act, {"action": "STOP\u0000"}), 400, "unknown action"),
            (http("POST", act), 400, "expected a JSON object"),
            (http("POST", act, raw=b"{" + b" " * MAX_BODY + b"}"), 413, "over"),
            (http("POST", f"{url}/api/sessions/nope/action", {"action": 1}), 404, "unknown"),
            (
                http("POST", f"{url}/api/sessions/..%2F..%2Fetc/action", {"action": 1}),
                404,
                "Not Found",
            ),
            (http("GET", f"{url}/../../etc/passwd"), 404, "Not Found"),
            (http("GET", f"{url}/static/../sessions.py"), 404, "Not Found"),
            (http("GET", f"{url}/api/sessions"), 405, "Method Not Allowed"),
        ]
        for (status, body), want, text in cases:
            assert status == want and text in body["error"], (status, body)
            assert "\n" not in json.dumps(body)
        status, r = http("POST", act, {"action": "turn_left"})  # still serving, names any case
        assert status == 200 and r["step"] == 1
        clock[0] = 61.0  # idle past the timeout: the session is gone, its episode given back
        status, r = http("POST", act, {"action": 1})
        assert status == 410 and "expired" in r["error"]
        status, r = http("POST", f"{url}/api/sessions")
        assert status == 200 and r["episode_id"] == first["episode_id"]
    assert parse_action("stop") == 0 and parse_action("Move_Forward") == 1
    assert parse_action(5) == 5
    for bad in ("../x", "\u017ftop", "\uff33TOP", " STOP", 1.0, None):
        with pytest.raises(TeleopError):
            parse_action(bad)


def test_token_off_loopback(data):
    root, folder, _ = data
    assert is_loopback("127.0.0.1") and is_loopback("localhost") and is_loopback("::1")
    assert is_loopback("127.3.0.9") and not is_loopback("0.0.0.0")
    assert not is_loopback("192.168.1.4") and not is_loopback("myhost")
    teleop = make_teleop(root, folder)
    with running(teleop, token="s3cret") as url:
        for path in ("/", "/api/info", "/teleop.js"):
            status, r = http("GET", url + path)
            assert status == 401 and "token" in r["error"]
        assert http("POST", f"{url}/api/sessions", headers={"X-Teleop-Token": "bad"})[0] == 401
        assert http("GET", f"{url}/?token=s3cret")[0] == 200
        # The page's own files load with the cookie that answer set; a wrong cookie is refused.
        assert http("GET", f"{url}/teleop.js", headers={"Cookie": "teleop_token=s3cret"})[0] == 200
        assert http("GET", f"{url}/teleop.js", headers={"Cookie": "teleop_token=x"})[0] == 401
        status, r = http("POST", f"{url}/api/sessions", headers={"X-Teleop-Token": "s3cret"})
        assert status == 200 and r["session"]


def test_journal_drops_the_step_in_flight_and_rejects_corruption(tmp_path):
    path = tmp_path / "journal.jsonl"
    j = Journal(path)
    j.append({"kind": "start", "attempt": "a", "scene_id": "s", "episode_id": "1"})
    j.append(
        {"kind": "step", "attempt": "a", "t": 1, "action": 1, "position": [0, 0, 0], "yaw": 0.0}
    )
    j.close()
    with open(path, "ab") as fh:
        fh.write(b'{"kind":"step","attempt":"a","t":2,"act')  # cut by a kill
    j = Journal(path)
    assert [a.attempt for a in j.discarded] == ["a"]
    assert j.attempts["a"].actions == [1] and j.attempts["a"].status == "abandoned"
    j.close()
    lines = path.read_text().splitlines()
    assert len(lines) == 3 and json.loads(lines[-1])["kind"] == "abandon"
    path.write_text(lines[0] + "\nnot json\n" + lines[1] + "\n")
    with pytest.raises(JournalError, match=r"journal.jsonl:2"):
        read_journal(path)
    path.write_text(lines[0] + "\n" + lines[1].replace('"t":1', '"t":3') + "\n")
    with pytest.raises(JournalError, match="follows step 0"):
        read_journal(path)


def test_cli_bad_input_is_exit_2(data, capsys):
    root, folder, _ = data
    busy = listen("127.0.0.1", 0)  # a port already taken
    for argv, text in (
        (["--resolution", "4"], "--resolution"),
        (["--port", "70000"], "--port"),
        (["--episodes", str(root / "none")], "no such"),
        (["--session-timeout", "0"], "--session-timeout"),
        (
            ["--episodes", str(folder), "--port", str(busy.getsockname()[1])],
            "cannot listen on 127.0.0.1",
        ),
    ):
        with pytest.raises(SystemExit) as exc:
            main(["teleop", "--data-dir", str(root), *argv])
        assert exc.value.code == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and text in err, err
    with pytest.raises(SystemExit) as exc:  # a journal of other episodes
        hd = root / "demos" / "v2" / "hd" / "S" / "train"
        hd.mkdir(parents=True, exist_ok=True)  # the busy port's run made it
        (hd / "journal.jsonl").write_text(
            json.dumps(
                {
                    "kind": "start",
                    "attempt": "x",
                    "scene_id": "embedded/v1/S-000099",
                    "episode_id": "7",
                }
            )
            + "\n"
        )
        main(["teleop", "--data-dir", str(root), "--episodes", str(folder)])
    assert exc.value.code == 2 and "S-000099" in capsys.readouterr().err


def test_a_dataset_write_that_fails_loses_nothing(data, monkeypatch):
    root, folder, actions = data
    teleop = make_teleop(root, folder)
    hd = root / "demos" / "v2" / "hd" / "S" / "train"
    with running(teleop) as url:
        sid = http("POST", f"{url}/api/sessions")[1]["session"]
        drive(url, sid, actions[:-1])

        def full(*args, **kw):
            raise OSError(28, "No space left on device")

        with monkeypatch.context() as m:
            m.setattr("pirlnav.teleop.record.write_shard", full)
            status, r = http("POST", f"{url}/api/sessions/{sid}/action", {"action": actions[-1]})
        assert status == 503 and "recorded in the journal" in r["error"], r
        assert "No space left" in r["error"] and not (hd / "index.npz").exists()
        status, r = http("POST", f"{url}/api/sessions/{sid}/next")  # the session goes on
        assert status == 200
        drive(url, r["session"], ["TURN_LEFT", "STOP"])  # the next end writes both houses' demos
    teleop.close()
    demos = load_demos(hd)
    assert len(demos) == 2 and [bool(x) for x in demos.success] == [True, False]


def test_a_restart_rebuilds_the_dataset_from_the_journal(data):
    root, folder, actions = data
    hd = root / "demos" / "v2" / "hd" / "S" / "train"
    teleop = make_teleop(root, folder)
    with running(teleop) as url:
        sid = http("POST", f"{url}/api/sessions")[1]["session"]
        drive(url, sid, actions)
    teleop.close()
    shard = next((hd / "content").glob("*.json.gz"))
    lines = (hd / "journal.jsonl").read_text().splitlines()
    assert json.loads(lines[-1])["kind"] == "end"
    (hd / "journal.jsonl").write_text("\n".join(lines[:-1]) + "\n")  # as if the end was lost
    make_teleop(root, folder).close()  # the journal records no demo now: neither does the dataset
    assert not shard.exists() and not (hd / "index.npz").exists()


def test_a_journal_that_cannot_be_written_loses_only_that_episode(data, monkeypatch):
    root, folder, _ = data
    teleop = make_teleop(root, folder)
    with running(teleop) as url:
        a = http("POST", f"{url}/api/sessions")[1]

        def full(record):
            raise OSError(28, "No space left on device")

        with monkeypatch.context() as m:
            m.setattr(teleop.journal, "append", full)
            status, r = http("POST", f"{url}/api/sessions/{a['session']}/action", {"action": 1})
        assert status == 503 and "No space left" in r["error"] and "lost" in r["error"]
        status, r = http("POST", f"{url}/api/sessions/{a['session']}/action", {"action": 1})
        assert status == 404  # the session is gone; its episode is free again
        assert http("POST", f"{url}/api/sessions")[1]["episode_id"] == a["episode_id"]
