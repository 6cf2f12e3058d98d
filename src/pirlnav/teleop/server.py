"""The teleoperation web server: the page and its JSON API (Starlette, served by uvicorn).

    GET    /                              the page (static/index.html)
    GET    /api/info                      actions, resolution, episodes recorded / left
    POST   /api/sessions                  a new session on the next episode
    POST   /api/sessions/{id}/action      {"action": "MOVE_FORWARD" or 1}: one step
    POST   /api/sessions/{id}/next        the next episode, once the current one ended
    DELETE /api/sessions/{id}             end the session

Errors are a 4xx with `{"error": "<one line>"}`; the server keeps serving. Who may talk to it
(OriginGuard, TokenMiddleware):

- on loopback, a request's Host must name this machine (localhost, 127.x or ::1, among them
  the bound address; any port, so an SSH tunnel works): a page on another name that resolves
  here (DNS rebinding) gets 421;
- everywhere, a POST or DELETE needs an Origin (or, without one, a Referer) of the page's own
  origin, http://HOST where HOST is the request's Host, and a JSON content type: another
  origin gets 403, another content type 415. So no other web page can drive it: a browser
  sends a foreign page's requests with that page's Origin, and a JSON body cross-origin
  needs a CORS preflight this server never grants;
- off loopback every request also needs the access token (`X-Teleop-Token` header or
  `?token=`).

No request path or field is ever used as a file path: the page's files are read once, from
a fixed list, when the app is made.
"""

from __future__ import annotations

import ipaddress
import json
import secrets
import socket
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from importlib import resources
from urllib.parse import urlsplit

from starlette.applications import Starlette
from starlette.concurrency import run_in_threadpool
from starlette.exceptions import HTTPException
from starlette.requests import Request
from starlette.responses import JSONResponse, Response
from starlette.routing import Route

from pirlnav.teleop.sessions import Teleop, TeleopError

MAX_BODY = 4096
"""Bytes a request body may have (an action is a few dozen)."""
STATIC = {
    "/": ("index.html", "text/html; charset=utf-8"),
    "/teleop.js": ("teleop.js", "text/javascript; charset=utf-8"),
    "/teleop.css": ("teleop.css", "text/css; charset=utf-8"),
}
TOKEN_HEADER = "x-teleop-token"
TOKEN_COOKIE = "teleop_token"


def is_loopback(host: str) -> bool:
    """Whether a --host only listens on this machine (127.0.0.0/8, ::1, localhost); a host
    name may resolve to any interface, so it is not."""
    return host == "localhost" or _is_loopback_ip(host.strip("[]"))


def host_name(authority: str) -> str:
    """The name part of a Host header ("[::1]:8765" -> "::1", "Localhost:80" -> "localhost")."""
    authority = authority.strip().lower()
    if authority.startswith("["):
        return authority[1:].split("]", 1)[0]
    return authority.rsplit(":", 1)[0] if authority.count(":") == 1 else authority


def error(status: int, message: str) -> JSONResponse:
    """The API's error answer: one line of JSON."""
    return JSONResponse({"error": message}, status_code=status)


async def read_json(request: Request, required: bool) -> dict:
    """The request's JSON object body, at most MAX_BODY bytes; TeleopError 400 / 413."""
    length = request.headers.get("content-length")
    if length is not None and (not length.isdigit() or int(length) > MAX_BODY):
        raise TeleopError(413, f"request body over {MAX_BODY} bytes")
    body = b""
    async for chunk in request.stream():
        body += chunk
        if len(body) > MAX_BODY:
            raise TeleopError(413, f"request body over {MAX_BODY} bytes")
    if not body.strip():
        if required:
            raise TeleopError(400, 'expected a JSON object body, e.g. {"action": "STOP"}')
        return {}
    try:
        data = json.loads(body)
    except (ValueError, UnicodeDecodeError):
        raise TeleopError(400, "request body is not valid JSON") from None
    except RecursionError:  # e.g. 4,000 nested [: the parser's stack, not the server's fault
        raise TeleopError(400, "request body is nested too deeply") from None
    if not isinstance(data, dict):
        raise TeleopError(400, "request body must be a JSON object")
    return data


def make_app(teleop: Teleop, token: str | None = None, loopback: bool = True) -> Starlette:
    """The ASGI app over a Teleop; with `token`, every request must carry it; `loopback`
    (served on this machine only) checks the Host header too (OriginGuard)."""
    files = {
        path: ((resources.files("pirlnav.teleop") / "static" / name).read_bytes(), kind)
        for path, (name, kind) in STATIC.items()
    }

    async def page(request: Request) -> Response:
        body, kind = files[request.url.path]
        return Response(body, media_type=kind, headers={"Cache-Control": "no-cache"})

    async def info(request: Request) -> Response:
        return JSONResponse(await run_in_threadpool(teleop.info))

    async def create(request: Request) -> Response:
        await read_json(request, required=False)
        return JSONResponse(await run_in_threadpool(teleop.create))

    async def action(request: Request) -> Response:
        data = await read_json(request, required=True)
        if "action" not in data:
            raise TeleopError(400, 'missing "action" (a name such as "MOVE_FORWARD", or an id)')
        sid = request.path_params["sid"]
        return JSONResponse(await run_in_threadpool(teleop.act, sid, data["action"]))

    async def next_episode(request: Request) -> Response:
        await read_json(request, required=False)
        sid = request.path_params["sid"]
        return JSONResponse(await run_in_threadpool(teleop.next, sid))

    async def end(request: Request) -> Response:
        return JSONResponse(await run_in_threadpool(teleop.end, request.path_params["sid"]))

    async def teleop_error(request: Request, exc: TeleopError) -> Response:
        return error(exc.status, exc.message)

    async def http_error(request: Request, exc: HTTPException) -> Response:
        return error(exc.status_code, str(exc.detail).splitlines()[0] if exc.detail else "error")

    async def server_error(request: Request, exc: Exception) -> Response:
        first = (str(exc).splitlines() or [""])[0]
        return error(500, f"internal error: {type(exc).__name__}: {first}")

    routes = [Route(p, page, methods=["GET"]) for p in STATIC] + [
        Route("/api/info", info, methods=["GET"]),
        Route("/api/sessions", create, methods=["POST"]),
        Route("/api/sessions/{sid}/action", action, methods=["POST"]),
        Route("/api/sessions/{sid}/next", next_episode, methods=["POST"]),
        Route("/api/sessions/{sid}", end, methods=["DELETE"]),
    ]
    app = Starlette(
        routes=routes,
        exception_handlers={
            TeleopError: teleop_error,
            HTTPException: http_error,
            Exception: server_error,
        },
    )
    if token is not None:
        app.add_middleware(TokenMiddleware, token=token)
    app.add_middleware(OriginGuard, check_host=loopback)  # outermost: runs first
    return app


LOOPBACK_NAMES = {"localhost."}
"""Loopback names `is_loopback` does not know (it knows localhost and the loopback IPs)."""
JSON_TYPES = {"application/json"}


class OriginGuard:
    """Refuses what another web page could send (see the module docstring): a Host that is
    not this machine (421, when `check_host`), and a POST / DELETE whose Origin (or Referer)
    is not http://HOST (403) or whose body is not declared JSON (415)."""

    def __init__(self, app, check_host: bool):
        self.app, self.check_host = app, check_host

    def refusal(self, scope) -> JSONResponse | None:
        """The answer refusing this request, or None to serve it."""
        request = Request(scope)
        host = request.headers.get("host", "")
        if self.check_host:  # served on loopback, so the bound address is one of these too
            name = host_name(host)
            if not (name in LOOPBACK_NAMES or is_loopback(name)):
                shown = host[:80] or "(none)"
                return error(
                    421,
                    f"Host {shown!r} is not this server's address: open the "
                    "page as http://127.0.0.1:PORT/ or http://localhost:PORT/",
                )
        if request.method not in ("POST", "DELETE"):
            return None
        origin = request.headers.get("origin")
        if origin is None and request.headers.get("referer"):
            parts = urlsplit(request.headers["referer"])
            origin = f"{parts.scheme}://{parts.netloc}"
        if origin is None:
            return error(
                403,
                f"a {request.method} needs an Origin header of this page's own "
                f"origin (http://{host})",
            )
        if origin.lower() != f"http://{host}".lower():
            return error(
                403,
                f"requests from {origin[:80]!r} are refused: only this page's "
                f"own origin (http://{host}) may drive the server",
            )
        kind = request.headers.get("content-type", "").split(";")[0].strip().lower()
        if kind not in JSON_TYPES:
            return error(
                415,
                "the body must be declared JSON (Content-Type: "
                f"application/json), got {kind or 'none'!r}",
            )
        return None

    async def __call__(self, scope, receive, send):
        if scope["type"] == "http":
            refused = self.refusal(scope)
            if refused is not None:
                await refused(scope, receive, send)
                return
        await self.app(scope, receive, send)


def _is_loopback_ip(name: str) -> bool:
    try:
        return ipaddress.ip_address(name).is_loopback
    except ValueError:
        return False


class TokenMiddleware:
    """Refuses (401) any request without the access token: an `X-Teleop-Token` header, a
    `token` query, or the cookie set when the page was opened with the token (so the page's
    script and style sheet load too)."""

    def __init__(self, app, token: str):
        self.app, self.token = app, token.encode()

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        request = Request(scope)
        given = (
            request.headers.get(TOKEN_HEADER)
            or request.query_params.get("token")
            or request.cookies.get(TOKEN_COOKIE)
            or ""
        )
        if not secrets.compare_digest(given.encode(), self.token):
            await error(401, "missing or wrong access token (see the server's output)")(
                scope, receive, send
            )
            return

        async def send_with_cookie(message):
            if message["type"] == "http.response.start":
                cookie = f"{TOKEN_COOKIE}={given}; Path=/; HttpOnly; SameSite=Strict"
                message["headers"] = [*message.get("headers", []), (b"set-cookie", cookie.encode())]
            await send(message)

        await self.app(scope, receive, send_with_cookie)


def listen(host: str, port: int) -> socket.socket:
    """A listening socket on host:port (port 0: any free port); ValueError naming the cause."""
    try:
        family, kind, proto, _, addr = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)[0]
        sock = socket.socket(family, kind, proto)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind(addr)
        sock.listen(64)
    except OSError as err:
        raise ValueError(f"cannot listen on {host}:{port} ({err.strerror or err})") from None
    return sock


@contextmanager
def serve_in_thread(
    teleop: Teleop,
    host: str = "127.0.0.1",
    port: int = 0,
    token: str | None = None,
    loopback: bool | None = None,
) -> Iterator[str]:
    """Serve `teleop` from a thread while the block runs (tests, benchmarks); yields the
    base URL. `loopback` (default: whether `host` is) checks the Host header."""
    import uvicorn

    sock = listen(host, port)
    app = make_app(teleop, token, loopback=is_loopback(host) if loopback is None else loopback)
    server = uvicorn.Server(uvicorn.Config(app, log_level="error", lifespan="off"))
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    deadline = time.monotonic() + 30
    while not server.started and thread.is_alive() and time.monotonic() < deadline:
        time.sleep(0.02)
    try:
        yield f"http://{host}:{sock.getsockname()[1]}"
    finally:
        server.should_exit = True
        thread.join(10)
        sock.close()


def serve(teleop: Teleop, host: str = "127.0.0.1", port: int = 8765, out=print) -> None:
    """Serve until interrupted; prints the page's address (with the token off loopback) once
    the simulator's kernels are compiled. The Teleop is closed (its journal unlocked) however
    this ends."""
    import uvicorn

    token = None if is_loopback(host) else secrets.token_urlsafe(18)
    sock = None
    try:
        sock = listen(host, port)  # a port in use fails here, before the warm-up's wait
        teleop.warm_up()
        bound = sock.getsockname()[1]
        shown = f"[{host}]" if ":" in host else host
        url = f"http://{shown}:{bound}/" + (f"?token={token}" if token else "")
        app = make_app(teleop, token, loopback=token is None)
        info = teleop.info()
        left = (
            f"{info['episodes'] - info['recorded']} of {info['episodes']} episodes to record"
            if not teleop.practice
            else "practice: nothing recorded"
        )
        out(f"pirlnav teleop: {url}  ({left})", flush=True)
        if token:
            out(
                f"pirlnav teleop: access token {token} (not loopback: every request needs it)",
                flush=True,
            )
        config = uvicorn.Config(app, log_level="warning", access_log=False, lifespan="off")
        uvicorn.Server(config).run(sockets=[sock])
    finally:
        if sock is not None:
            sock.close()
        teleop.close()
