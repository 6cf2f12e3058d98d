"""Who may drive the teleop server (server.OriginGuard): requests as another web page or a DNS
rebinding would send them are refused and change nothing; the page's own requests pass."""

import shutil

import pytest
from teleop_helpers import http, make_teleop, running

from pirlnav.teleop.server import host_name


@pytest.fixture
def data(teleop_data, tmp_path):
    src, folder, actions = teleop_data
    shutil.copytree(src / "houses", tmp_path / "houses")
    return tmp_path, folder, actions


def sessions(url) -> int:
    return http("GET", f"{url}/api/info")[1]["sessions"]


def test_host_name():
    assert host_name("127.0.0.1:8765") == "127.0.0.1" and host_name("LocalHost") == "localhost"
    assert host_name("[::1]:80") == "::1" and host_name("evil.example.com:1") == "evil.example.com"
    assert host_name("") == ""


def test_foreign_host_origin_and_content_type_are_refused(data):
    root, folder, _ = data
    teleop = make_teleop(root, folder)
    with running(teleop) as url:
        port = url.rsplit(":", 1)[1]
        evil = {"Host": f"evil.example.com:{port}", "Origin": f"http://evil.example.com:{port}"}
        # DNS rebinding: a page loaded from another name that resolves here.
        for method, path in (("GET", "/"), ("GET", "/api/info"), ("POST", "/api/sessions")):
            status, r = http(method, url + path, headers=evil)
            assert status == 421 and "is not this server's address" in r["error"], (path, r)
        # CSRF: another origin, no origin at all, "null", a form's or text/plain body.
        refused = [
            ({"Origin": "http://evil.example.com"}, 403, "refused"),
            ({"Origin": f"http://127.0.0.1:{int(port) + 1}"}, 403, "refused"),  # another local port
            ({"Origin": "null"}, 403, "refused"),
            ({"Origin": f"https://127.0.0.1:{port}"}, 403, "refused"),
            ({"Origin": None}, 403, "needs an Origin"),
            ({"Origin": None, "Referer": "http://evil.example.com/page.html"}, 403, "refused"),
            ({"Content-Type": "text/plain"}, 415, "declared JSON"),
            ({"Content-Type": "application/x-www-form-urlencoded"}, 415, "declared JSON"),
            ({"Content-Type": None}, 415, "declared JSON"),
        ]
        for headers, want, text in refused:
            status, r = http("POST", f"{url}/api/sessions", headers=headers)
            assert status == want and text in r["error"], (headers, status, r)
            assert "\n" not in r["error"]
        assert sessions(url) == 0  # none of them made a session
        # The page's own requests pass: Origin, or only a Referer, of the page; any loopback name.
        status, s = http("POST", f"{url}/api/sessions")
        assert status == 200
        headers = {"Origin": None, "Referer": f"{url}/"}
        act = f"{url}/api/sessions/{s['session']}/action"
        assert http("POST", act, {"action": "TURN_LEFT"}, headers=headers)[0] == 200
        status, r = http("POST", act, {"action": "TURN_LEFT"}, headers={"Origin": "http://x.org"})
        assert status == 403 and r["error"]
        local = {
            "Host": f"localhost:{port}",
            "Origin": f"http://localhost:{port}",
            "Content-Type": "application/json; charset=utf-8",
        }
        assert http("POST", act, {"action": "MOVE_FORWARD"}, headers=local)[0] == 200
        # Through an SSH tunnel the browser's Host and Origin name the tunnel's port.
        tunnel = {"Host": "localhost:9999", "Origin": "http://localhost:9999"}
        status, r = http("POST", act, {"action": "LOOK_DOWN"}, headers=tunnel)
        assert status == 200 and r["step"] == 3
        end = f"{url}/api/sessions/{s['session']}"  # DELETE: the same rule
        assert http("DELETE", end, headers={"Origin": "http://evil.example.com"})[0] == 403
        assert sessions(url) == 1
        assert http("DELETE", end)[0] == 200 and sessions(url) == 0


def test_off_loopback_the_origin_rule_holds_beside_the_token(data):
    root, folder, _ = data
    # As `serve` makes the app for --host 0.0.0.0: the Host is not checked, the token is.
    with running(make_teleop(root, folder), token="tok", loopback=False) as url:
        other = {"Host": "myhost.lan:8765", "Origin": "http://myhost.lan:8765"}
        assert http("POST", f"{url}/api/sessions", headers=other)[0] == 401  # the token first
        other["X-Teleop-Token"] = "tok"
        assert http("POST", f"{url}/api/sessions", headers=other)[0] == 200  # any name, with it
        other["Origin"] = "http://evil.example.com"
        assert http("POST", f"{url}/api/sessions", headers=other)[0] == 403
