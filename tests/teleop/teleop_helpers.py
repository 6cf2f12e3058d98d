"""Helpers of the teleop tests: a Teleop over the test episodes, a real uvicorn server on a
free loopback port in a thread, and one HTTP request."""

import json
import threading
import time
import urllib.error
import urllib.request
from contextlib import contextmanager
from pathlib import Path

from pirlnav.task.dataset import read_dataset
from pirlnav.teleop.server import listen, make_app
from pirlnav.teleop.sessions import Teleop


def make_teleop(data: Path, folder: Path, **kw) -> Teleop:
    """A Teleop recording into DATA/demos/hd/S/train."""
    return Teleop(read_dataset(folder), data / "houses", data / "demos" / "hd" / "S" / "train",
                  "train", **{"resolution": 32, **kw})


@contextmanager
def running(teleop: Teleop, token: str | None = None):
    """Serve `teleop` on 127.0.0.1 (a free port) in a thread; yields the base URL."""
    import uvicorn

    sock = listen("127.0.0.1", 0)
    server = uvicorn.Server(uvicorn.Config(make_app(teleop, token), log_level="error",
                                           lifespan="off"))
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    deadline = time.monotonic() + 20
    while not server.started and time.monotonic() < deadline:
        time.sleep(0.02)
    try:
        yield f"http://127.0.0.1:{sock.getsockname()[1]}"
    finally:
        server.should_exit = True
        thread.join(10)
        sock.close()


def http(method: str, url: str, body=None, headers=None, raw: bytes | None = None):
    """(status, parsed JSON or text) of one request; 4xx / 5xx are returned, not raised."""
    data = raw if raw is not None else (json.dumps(body).encode() if body is not None else None)
    req = urllib.request.Request(url, data=data, method=method, headers={
        "Content-Type": "application/json", **(headers or {})})
    try:
        with urllib.request.urlopen(req, timeout=30) as res:
            status, text = res.status, res.read().decode()
    except urllib.error.HTTPError as err:
        status, text = err.code, err.read().decode()
    try:
        return status, json.loads(text)
    except ValueError:
        return status, text
