"""The page in a real browser (headless Debian chromium through selenium): an SP expert's
actions played as key presses record a demo that replays to success; the practice map."""

import shutil

import pytest
from teleop_helpers import make_teleop, running

from pirlnav.config import EnvConfig
from pirlnav.experts.demos import load_demos
from pirlnav.experts.replay import verify_replay
from pirlnav.sim.agent import ACTION_NAMES
from pirlnav.task.env import load_houses
from pirlnav.teleop.driver import chrome, find_browser, open_page, press_actions, wait_for

FOUND = find_browser()
pytestmark = pytest.mark.skipif(isinstance(FOUND, str), reason=f"browser tests skipped: {FOUND}")


@pytest.fixture(scope="module")
def driver():
    d = chrome()
    yield d
    d.quit()


@pytest.fixture
def data(teleop_data, tmp_path):
    src, folder, actions = teleop_data
    shutil.copytree(src / "houses", tmp_path / "houses")
    return tmp_path, folder, actions


def test_sp_actions_by_keyboard_record_a_demo_that_replays(data, driver):
    root, folder, actions = data
    assert actions[-1] == "STOP" and len(actions) > 3
    with running(make_teleop(root, folder, resolution=64)) as url:
        open_page(driver, url + "/")
        title = driver.find_element("id", "instruction").text
        assert title.startswith("Find a ")
        # Arrow keys for the first half, letters after: both maps are exercised.
        from selenium.webdriver.common.keys import Keys

        arrows = {
            "MOVE_FORWARD": Keys.ARROW_UP,
            "TURN_LEFT": Keys.ARROW_LEFT,
            "TURN_RIGHT": Keys.ARROW_RIGHT,
        }
        half = len(actions) // 2
        lat = press_actions(driver, actions[:half], keys=arrows)
        lat += press_actions(driver, actions[half:])
        wait_for(driver, "!document.getElementById('result').hidden")
        result = driver.find_element("id", "result-text").text
        assert result.startswith("Found it in"), result
        assert driver.find_element("id", "step").text == str(len(actions))
    assert [x["action"] for x in lat] == actions and all(x["ms"] > 0 for x in lat)
    demos = load_demos(root / "demos" / "v2" / "hd" / "S" / "train")
    assert [ACTION_NAMES[a] for a in demos.actions] == actions and bool(demos.success[0])
    houses = load_houses(demos.episodes, root / "houses")
    assert verify_replay(demos, houses, EnvConfig(num_envs=1)) == 1


def test_practice_shows_the_map_and_records_nothing(data, driver):
    root, folder, actions = data
    with running(make_teleop(root, folder, practice=True)) as url:
        open_page(driver, url + "/")
        assert driver.find_element("id", "practice").is_displayed()
        moves = actions[: actions.index("MOVE_FORWARD") + 1]  # turns, then a step: a line
        press_actions(driver, moves)
        assert wait_for(driver, "window.teleop.state.path.length") == len(moves) + 1
        # The path is drawn: the map canvas has the path's blue somewhere.
        blue = driver.execute_script(
            "const c = document.getElementById('map'), d = c.getContext('2d')"
            ".getImageData(0, 0, c.width, c.height).data; let n = 0;"
            "for (let i = 0; i < d.length; i += 4) if (d[i] === 78 && d[i + 1] === 161) n++;"
            "return n;"
        )
        assert blue > 0
    assert not (root / "demos").exists()


def test_presses_queue_in_order_and_a_held_key_does_not_pile_up(data, driver):
    root, folder, _ = data
    with running(make_teleop(root, folder)) as url:
        open_page(driver, url + "/")
        keys = ["a", "a", "d", "w", "e"]  # pressed faster than frames come back
        driver.execute_script(
            "for (const key of arguments[0]) document.dispatchEvent("
            "new KeyboardEvent('keydown', {key}));",
            keys,
        )
        wait_for(driver, "window.teleop.latencies.length >= 5")
        got = driver.execute_script("return window.teleop.latencies.map((x) => x.action)")
        assert got == ["TURN_LEFT", "TURN_LEFT", "TURN_RIGHT", "MOVE_FORWARD", "LOOK_DOWN"]
        # 20 auto-repeats of a held key at once: one goes out, one waits, the rest are dropped.
        driver.execute_script(
            "for (let i = 0; i < 20; i++) document.dispatchEvent("
            "new KeyboardEvent('keydown', {key: 'a', repeat: true}));"
        )
        wait_for(driver, "window.teleop.latencies.length >= 7")
        wait_for(driver, "!window.teleop.state.busy")
        assert driver.execute_script("return window.teleop.latencies.length") == 7
        assert driver.find_element("id", "step").text == "7"


def test_the_page_passes_the_token_on(data, driver):
    root, folder, actions = data
    with running(make_teleop(root, folder), token="tok3n") as url:
        open_page(driver, url + "/?token=tok3n")
        assert press_actions(driver, actions[:1])[0]["action"] == actions[0]


@pytest.fixture
def foreign_page():
    """Another local origin (a second port on 127.0.0.1) serving an empty page."""
    import threading
    from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

    class Page(BaseHTTPRequestHandler):
        def do_GET(self):
            body = b"<!doctype html><title>elsewhere</title><p>another site"
            self.send_response(200)
            self.send_header("Content-Type", "text/html")
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, *args):
            pass

    server = ThreadingHTTPServer(("127.0.0.1", 0), Page)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    yield f"http://127.0.0.1:{server.server_address[1]}"
    server.shutdown()


ATTACK = """
const [target, sid, done] = arguments;
const text = {"Content-Type": "text/plain"}, json = {"Content-Type": "application/json"};
const step = '{"action": "MOVE_FORWARD"}';
const tries = [
  ["/api/sessions", {method: "POST", mode: "no-cors", headers: text, body: "{}"}],
  ["/api/sessions", {method: "POST", mode: "no-cors"}],
  ["/api/sessions", {method: "POST", headers: json, body: "{}"}],
  [`/api/sessions/${sid}/action`, {method: "POST", mode: "no-cors", headers: text, body: step}],
  [`/api/sessions/${sid}/action`, {method: "POST", headers: json, body: step}],
];
Promise.all(tries.map(([path, init]) => fetch(target + path, init).then(
  (r) => r.status, () => "blocked"))).then(done);
"""
"""Requests another page can send to the server at arguments[0]: each one's status (0 for an
opaque no-cors answer) or "blocked" (the browser refused it: no CORS preflight granted)."""


def test_another_local_origin_cannot_drive_it(data, driver, foreign_page):
    from teleop_helpers import http

    root, folder, _ = data
    with running(make_teleop(root, folder)) as url:
        sid = http("POST", f"{url}/api/sessions")[1]["session"]
        driver.get(foreign_page + "/")
        got = driver.execute_async_script(ATTACK, url, sid)
        # no-cors answers are opaque (status 0); the JSON ones fail their CORS preflight.
        assert got == [0, 0, "blocked", 0, "blocked"], got
        assert http("GET", f"{url}/api/info")[1]["sessions"] == 1  # no session was made
        status, r = http("POST", f"{url}/api/sessions/{sid}/action", {"action": "TURN_LEFT"})
        assert status == 200 and r["step"] == 1  # and no step was taken


def test_a_rebound_name_gets_no_page_and_no_session(data):
    from teleop_helpers import http

    root, folder, _ = data
    with running(make_teleop(root, folder)) as url:
        port = url.rsplit(":", 1)[1]
        rebound = chrome(
            args=("--host-resolver-rules=MAP evil.example.com 127.0.0.1", "--no-proxy-server")
        )
        try:
            rebound.get(f"http://evil.example.com:{port}/")  # resolves here, as after rebinding
            body = rebound.find_element("tag name", "body").text
            assert "is not this server's address" in body, body
            got = rebound.execute_async_script(ATTACK, f"http://evil.example.com:{port}", "x")
            assert got == [421] * 5, got  # same-origin now, so readable: refused by Host
        finally:
            rebound.quit()
        assert http("GET", f"{url}/api/info")[1]["sessions"] == 0


def test_the_page_recovers_from_a_restart(data, driver):
    root, folder, actions = data
    teleop = make_teleop(root, folder)
    with running(teleop) as url:
        open_page(driver, url + "/")
        press_actions(driver, actions[:1])
    teleop.close()
    port = int(url.rsplit(":", 1)[1])
    with running(make_teleop(root, folder), port=port):  # the server is back, sessions gone
        from selenium.webdriver.common.action_chains import ActionChains

        ActionChains(driver).send_keys("w").perform()
        text = wait_for(
            driver,
            "document.getElementById('message').textContent.includes("
            "'Press Enter') && document.getElementById('message').textContent",
        )
        assert "unknown session" in text, text
        ActionChains(driver).send_keys("\ue007").perform()  # Enter: a new session
        wait_for(driver, "window.teleop.state.session && !window.teleop.state.done")
        assert driver.find_element("id", "step").text == "0"
        assert press_actions(driver, actions[:1])[0]["action"] == actions[0]
        assert driver.find_element("id", "step").text == "1"
