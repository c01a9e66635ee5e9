"""The console's web server: the page, ``GET /api/state``, the report and the WebSocket.

Security (the console drives a robot and writes a study):

- a random token per ``serve`` (``secrets.token_urlsafe``) is required on every request: the
  ``token`` query parameter, an ``X-Console-Token`` or ``Authorization: Bearer`` header, or the
  cookie the page gets when opened with ``?token=`` (``HttpOnly``, ``SameSite=Strict``); without
  it HTTP answers 401 and the WebSocket is closed with 1008 (policy violation);
- the ``Host`` must be the console's own address (no DNS rebinding), and an ``Origin``, which a
  WebSocket must always carry, must be the console's own origin (403 / 1008 otherwise);
- every socket message is parsed against a schema (:mod:`shared_autonomy.console.protocol`)
  and checked against the open prompt; a refusal comes back with its reason and changes
  nothing; each connection has a token bucket, and a flood beyond it is dropped with a reason;
- one tab holds control (the first to connect, kept across its reloads); other tabs watch.

Socket protocol (JSON text frames). From the page::

    {"type": "hello", "client": "<tab id>"}              first, on every (re)connection
    {"type": "signals", "prompt": 7, "override": false,   the answer to prompt 7; all empty
     "satisfaction": 1, "direct_action": null}            is Continue
    {"type": "questionnaire", "run": 3, "scores": [6, 5, 7, 6, 5]}
    {"type": "take_control"}                              when no tab holds control
    {"type": "ping"}

From the console::

    {"type": "state", "state": {...snapshot...},          on connecting, then after every
     "you": {"control": true, "why": "", "greeted": true}, change, to every tab ("greeted":
     "control": {"held": true, "tabs": 2}}              this tab's hello was processed)
    {"type": "accepted", "request": "signals"}
    {"type": "refused", "request": "signals", "reason": "..."}
    {"type": "pong"}
"""

from __future__ import annotations

import asyncio
import json
import logging
import secrets
import socket
import threading
import time
from collections.abc import AsyncIterator, Awaitable, Callable
from contextlib import asynccontextmanager
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any
from urllib.parse import quote

from fastapi import FastAPI, Request, WebSocket, WebSocketDisconnect
from fastapi.responses import FileResponse, JSONResponse, Response

from shared_autonomy.channels import Signals
from shared_autonomy.errors import ConfigError

from .protocol import HelloMessage, QuestionnaireMessage, SignalsMessage, parse_message
from .web_operator import Snapshot, WebOperator

log = logging.getLogger(__name__)

POLICY_VIOLATION = 1008
"""WebSocket close code for a refused connection (RFC 6455 §7.4.1)."""

_LOOPBACK = ("127.0.0.1", "localhost", "::1")
_ANY = ("0.0.0.0", "::", "")
_STATIC = {"app.js": "text/javascript", "style.css": "text/css"}


@dataclass(frozen=True)
class ConsoleSettings:
    """How the console serves (defaults: loopback only, a fresh token)."""

    host: str = "127.0.0.1"
    """Address to bind; anything but loopback exposes the console to the network."""
    port: int = 8765
    """TCP port (the bound one when 0 was asked)."""
    token: str = field(default_factory=lambda: secrets.token_urlsafe(24))
    """The session token every request must carry."""
    rate: float = 20.0
    """Messages per second a connection may send on average (token bucket refill)."""
    burst: int = 40
    """Messages a connection may send at once (token bucket size)."""
    report_dir: Path | None = None
    """Folder of the analysis report (``report.html``), served under ``/report/``."""

    def __post_init__(self) -> None:
        if len(self.token) < 16:
            raise ConfigError("console token must be at least 16 characters")
        if self.rate <= 0 or self.burst < 1:
            raise ConfigError(f"rate = {self.rate}, burst = {self.burst} must be positive")

    @property
    def cookie(self) -> str:
        """Name of the token cookie (per port: cookies do not tell ports apart)."""
        return f"sa_console_{self.port}"

    @property
    def url(self) -> str:
        """The address to open, token included."""
        host = self.host
        if host in _ANY:
            host = "127.0.0.1"
        elif ":" in host:
            host = f"[{host}]"
        return f"http://{host}:{self.port}/?token={quote(self.token)}"

    def host_allowed(self, header: str | None) -> bool:
        """Whether a ``Host`` header names this console (any host when bound to all)."""
        if header is None:
            return False
        if self.host in _ANY:
            return True
        names = _LOOPBACK if self.host in _LOOPBACK else (self.host,)
        wanted = {f"[{n}]:{self.port}" if ":" in n else f"{n}:{self.port}" for n in names}
        return header.lower() in wanted

    def origin_allowed(self, origin: str | None, host: str | None) -> bool:
        """Whether ``origin`` is the console's own (the origin of the host it was asked at)."""
        return origin is not None and host is not None and origin.lower() == f"http://{host}"


class TokenBucket:
    """Allow ``rate`` events per second on average and ``burst`` at once.

    >>> bucket = TokenBucket(rate=1.0, burst=2, clock=lambda: 0.0)
    >>> [bucket.take() for _ in range(3)]
    [True, True, False]
    """

    def __init__(
        self, rate: float, burst: int, clock: Callable[[], float] = time.monotonic
    ) -> None:
        self.rate, self.burst, self.clock = rate, float(burst), clock
        self.tokens = float(burst)
        self.stamp = clock()

    def take(self) -> bool:
        now = self.clock()
        self.tokens = min(self.burst, self.tokens + (now - self.stamp) * self.rate)
        self.stamp = now
        if self.tokens >= 1.0:
            self.tokens -= 1.0
            return True
        return False


@dataclass(eq=False)
class _Connection:
    outbox: asyncio.Queue[dict[str, Any] | None]
    bucket: TokenBucket
    client: str | None = None
    dropped: int = 0
    last_flood_notice: float = -1e9

    def put(self, message: dict[str, Any] | None) -> None:
        """Queue ``message`` for the socket (``None`` ends the sender)."""
        self.outbox.put_nowait(message)


class _Hub:
    """The event loop's side: connections, who holds control, the latest snapshot."""

    def __init__(self, operator: WebOperator) -> None:
        self.operator = operator
        self.connections: list[_Connection] = []
        self.holder: str | None = None
        self.latest: Snapshot = operator.snapshot()
        self.loop: asyncio.AbstractEventLoop | None = None

    def listener(self, snapshot: Snapshot) -> None:
        """Operator subscriber: hand the snapshot to the event loop (any thread)."""
        loop = self.loop
        if loop is not None and not loop.is_closed():
            loop.call_soon_threadsafe(self.publish, snapshot)

    def publish(self, snapshot: Snapshot) -> None:
        if snapshot["version"] < self.latest["version"]:
            return
        self.latest = snapshot
        self.broadcast()

    def broadcast(self) -> None:
        for conn in self.connections:
            conn.put(self.state_message(conn))

    def state_message(self, conn: _Connection) -> dict[str, Any]:
        greeted = conn.client is not None
        control = greeted and conn.client == self.holder
        if control:
            why = ""
        elif not greeted:
            why = "connecting: this tab has not said hello yet"
        elif self.holder is None:
            why = "no tab holds control: press Take control to operate from this tab"
        else:
            why = "another tab holds control: this tab only watches"
        return {
            "type": "state",
            "state": self.latest,
            "you": {"control": control, "why": why, "greeted": greeted},
            "control": self.control(),
        }

    def control(self) -> dict[str, Any]:
        return {"held": self.holder is not None, "tabs": len(self.connections)}

    def hello(self, conn: _Connection, client: str) -> str | None:
        if conn.client is not None and conn.client != client:
            return "this connection already said hello as another tab"
        conn.client = client
        if self.holder is None:
            self.holder = client
        self.broadcast()
        return None

    def take_control(self, conn: _Connection) -> str | None:
        if conn.client == self.holder:
            return None
        if self.holder is not None:
            return "another tab holds control: close it (or let it disconnect) first"
        self.holder = conn.client
        self.broadcast()
        return None

    def leave(self, conn: _Connection) -> None:
        if conn in self.connections:
            self.connections.remove(conn)
        if self.holder is not None and all(c.client != self.holder for c in self.connections):
            self.holder = None  # a reload of the same tab takes it back on its hello
        self.broadcast()


def _static(name: str) -> Path:
    return Path(str(resources.files("shared_autonomy.console") / "static" / name))


def _token_of(settings: ConsoleSettings, query: Any, headers: Any, cookies: Any) -> str | None:
    auth = headers.get("authorization", "")
    bearer = auth[7:].strip() if auth.lower().startswith("bearer ") else None
    token: str | None = (
        query.get("token")
        or headers.get("x-console-token")
        or bearer
        or cookies.get(settings.cookie)
    )
    return token


def _token_ok(settings: ConsoleSettings, token: str | None) -> bool:
    return token is not None and secrets.compare_digest(
        token.encode("utf-8", "replace"), settings.token.encode("utf-8")
    )


def create_app(
    operator: WebOperator,
    settings: ConsoleSettings,
    worker: threading.Thread | None = None,
) -> FastAPI:
    """The console app for ``operator``; ``worker`` (the participant's runs) starts with it."""
    hub = _Hub(operator)

    @asynccontextmanager
    async def lifespan(_: FastAPI) -> AsyncIterator[None]:
        hub.loop = asyncio.get_running_loop()
        operator.subscribe(hub.listener)
        hub.latest = operator.snapshot()
        if worker is not None and not worker.is_alive():
            worker.start()
        try:
            yield
        finally:
            operator.close()
            if worker is not None:
                await asyncio.to_thread(worker.join, 10.0)

    app = FastAPI(
        title="shared-autonomy operator console",
        lifespan=lifespan,
        docs_url=None,
        redoc_url=None,
        openapi_url=None,
    )

    @app.middleware("http")
    async def guard(
        request: Request, call_next: Callable[[Request], Awaitable[Response]]
    ) -> Response:
        host = request.headers.get("host")
        if not settings.host_allowed(host):
            return _refuse(403, f"host {host!r} is not this console's address")
        origin = request.headers.get("origin")
        if origin is not None and not settings.origin_allowed(origin, host):
            return _refuse(403, f"origin {origin!r} is not this console's own")
        token = _token_of(settings, request.query_params, request.headers, request.cookies)
        if not _token_ok(settings, token):
            return _refuse(
                401,
                "the session token is missing or wrong: open the URL that "
                "`shared-autonomy serve` printed (it ends in ?token=…)",
            )
        response = await call_next(request)
        response.headers["Cache-Control"] = "no-store"
        response.headers["X-Content-Type-Options"] = "nosniff"
        response.headers["Referrer-Policy"] = "no-referrer"
        response.headers["X-Frame-Options"] = "DENY"
        if "content-security-policy" not in response.headers:
            response.headers["Content-Security-Policy"] = (
                "default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' data:; "
                f"connect-src 'self' ws://{host}; base-uri 'none'; form-action 'none'; "
                "frame-ancestors 'none'"
            )
        if request.query_params.get("token"):
            response.set_cookie(
                settings.cookie, settings.token, httponly=True, samesite="strict", path="/"
            )
        return response

    @app.get("/")
    async def index() -> FileResponse:
        return FileResponse(_static("index.html"), media_type="text/html")

    @app.get("/static/{name}")
    async def static(name: str) -> Response:
        if name not in _STATIC:
            return _refuse(404, f"no static file {name!r}")
        return FileResponse(_static(name), media_type=_STATIC[name])

    @app.get("/api/state")
    async def state() -> JSONResponse:
        return JSONResponse({**operator.snapshot(), "control": hub.control()})

    @app.get("/report/{path:path}")
    async def report(path: str) -> Response:
        folder = settings.report_dir
        if folder is None:
            return _refuse(404, "this console writes no report")
        root = folder.resolve()
        target = (root / path).resolve()
        if not target.is_relative_to(root) or not target.is_file():
            return _refuse(404, f"no report file {path!r} (yet)")
        response = FileResponse(target)
        # The report is self-contained: inline styles and embedded images, no scripts.
        response.headers["Content-Security-Policy"] = (
            "default-src 'none'; style-src 'unsafe-inline'; img-src data: 'self'; "
            "frame-ancestors 'none'"
        )
        return response

    @app.websocket("/ws")
    async def ws(websocket: WebSocket) -> None:
        await websocket.accept()
        headers = websocket.headers
        host, origin = headers.get("host"), headers.get("origin")
        token = _token_of(settings, websocket.query_params, headers, websocket.cookies)
        reason = None
        if not settings.host_allowed(host):
            reason = "host is not this console's address"
        elif not settings.origin_allowed(origin, host):
            reason = "origin is not this console's own"
        elif not _token_ok(settings, token):
            reason = "session token missing or wrong"
        if reason is not None:
            await websocket.close(code=POLICY_VIOLATION, reason=reason)
            return
        conn = _Connection(asyncio.Queue(), TokenBucket(settings.rate, settings.burst))
        hub.connections.append(conn)
        conn.put(hub.state_message(conn))
        pump = asyncio.create_task(_pump(websocket, conn))
        try:
            while True:
                message = await websocket.receive()
                if message["type"] == "websocket.disconnect":
                    break
                raw = message.get("text")
                if raw is None:
                    raw = message.get("bytes") or b""
                _handle(hub, conn, raw)
        except WebSocketDisconnect:
            pass
        finally:
            conn.put(None)
            hub.leave(conn)
            await asyncio.gather(pump, return_exceptions=True)

    return app


def _refuse(status: int, reason: str) -> JSONResponse:
    return JSONResponse({"error": reason}, status_code=status)


async def _pump(websocket: WebSocket, conn: _Connection) -> None:
    """Send the connection's outbox in order (one writer per socket)."""
    while True:
        message = await conn.outbox.get()
        if message is None:
            return
        try:
            await websocket.send_text(json.dumps(message, allow_nan=False))
        except Exception:  # the peer went away; the receive loop sees the disconnect
            return


def _handle(hub: _Hub, conn: _Connection, raw: str | bytes) -> None:
    if not conn.bucket.take():
        conn.dropped += 1
        now = time.monotonic()
        if now - conn.last_flood_notice >= 1.0:
            conn.last_flood_notice = now
            conn.put(
                {
                    "type": "refused",
                    "request": None,
                    "reason": f"too many messages: at most {hub_rate(conn)} per second; "
                    f"{conn.dropped} dropped so far",
                }
            )
        return
    message = parse_message(raw)
    if isinstance(message, str):
        conn.put({"type": "refused", "request": None, "reason": message})
        return
    kind = message.type
    reason: str | None
    if kind == "ping":
        conn.put({"type": "pong"})
        return
    if isinstance(message, HelloMessage):
        reason = hub.hello(conn, message.client)
    elif conn.client is None:
        reason = "send hello first: the console does not know this tab yet"
    elif kind == "take_control":
        reason = hub.take_control(conn)
    elif conn.client != hub.holder:
        reason = hub.state_message(conn)["you"]["why"]
    elif isinstance(message, SignalsMessage):
        signals = Signals(message.override, message.satisfaction, message.direct_action)
        reason = hub.operator.submit(message.prompt, signals)
    elif isinstance(message, QuestionnaireMessage):
        reason = hub.operator.submit_questionnaire(message.run, list(message.scores))
    else:  # pragma: no cover - the schema admits no other type
        reason = f"unhandled message type {kind!r}"
    if reason is None:
        conn.put({"type": "accepted", "request": kind})
    else:
        conn.put({"type": "refused", "request": kind, "reason": reason})


def hub_rate(conn: _Connection) -> str:
    return f"{conn.bucket.rate:g} (bursts of {conn.bucket.burst:g})"


# --------------------------------------------------------------------------- serving


def bind(host: str, port: int) -> socket.socket:
    """A listening TCP socket on ``host:port`` (port 0: a free one)."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
    except OSError as error:
        sock.close()
        raise ConfigError(
            f"--host {host} --port {port}: cannot listen there ({error.strerror}); "
            "choose another --port (0 picks a free one)"
        ) from None
    sock.listen(64)
    sock.set_inheritable(True)
    return sock


class ConsoleServer:
    """uvicorn serving ``app`` on an already bound socket, in this thread or a background one."""

    def __init__(self, app: FastAPI, sock: socket.socket, log_level: str = "warning") -> None:
        import uvicorn

        self.sock = sock
        config = uvicorn.Config(
            app,
            log_level=log_level,
            ws_max_size=64 * 1024,
            timeout_graceful_shutdown=3,
            lifespan="on",
        )
        self.server = uvicorn.Server(config)
        self.thread: threading.Thread | None = None

    def serve_forever(self) -> None:
        """Serve until interrupted (Ctrl-C)."""
        self.server.run(sockets=[self.sock])

    def start(self, timeout: float = 30.0) -> None:
        """Serve from a background thread; return once the server accepts connections."""
        self.thread = threading.Thread(
            target=self.server.run, kwargs={"sockets": [self.sock]}, daemon=True
        )
        self.thread.start()
        deadline = time.monotonic() + timeout
        while not self.server.started:
            if not self.thread.is_alive() or time.monotonic() > deadline:
                raise ConfigError("the console server did not start")
            time.sleep(0.02)

    def stop(self) -> None:
        self.server.should_exit = True
        if self.thread is not None:
            self.thread.join(15.0)
        self.sock.close()
