"""Helpers of the teleop tests: a Teleop over the test episodes, a real uvicorn server on a
free loopback port in a thread (server.serve_in_thread), and one HTTP request."""

import json
import urllib.error
import urllib.parse
import urllib.request
from pathlib import Path

from pirlnav.task.dataset import read_dataset
from pirlnav.teleop.server import serve_in_thread
from pirlnav.teleop.sessions import Teleop


def make_teleop(data: Path, folder: Path, **kw) -> Teleop:
    """A Teleop recording into DATA/demos/v2/hd/S/train."""
    return Teleop(
        read_dataset(folder),
        data / "houses",
        data / "demos" / "v2" / "hd" / "S" / "train",
        "train",
        **{"resolution": 32, **kw},
    )


running = serve_in_thread
"""Serve a Teleop on a free loopback port while a block runs; yields the base URL."""


def http(method: str, url: str, body=None, headers=None, raw: bytes | None = None):
    """(status, parsed JSON or text) of one request, sent as the page sends it (a JSON
    content type, the Origin of `url`); a header given as None is left out. 4xx / 5xx are
    returned, not raised."""
    data = raw if raw is not None else (json.dumps(body).encode() if body is not None else None)
    parts = urllib.parse.urlsplit(url)
    sent = {
        "Content-Type": "application/json",
        "Origin": f"{parts.scheme}://{parts.netloc}",
        **(headers or {}),
    }
    req = urllib.request.Request(
        url, data=data, method=method, headers={k: v for k, v in sent.items() if v is not None}
    )
    try:
        with urllib.request.urlopen(req, timeout=30) as res:
            status, text = res.status, res.read().decode()
    except urllib.error.HTTPError as err:
        status, text = err.code, err.read().decode()
    try:
        return status, json.loads(text)
    except ValueError:
        return status, text
