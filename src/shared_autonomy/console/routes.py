"""The console's routes: the participant's page, the experimenter's dashboard, their files,
their states (``GET /api/state``, ``GET /api/experimenter/state``), the report, the sockets.

Every HTTP request has passed :func:`~shared_autonomy.console.security.authorize` (the app's
middleware) before it reaches a route here; the WebSocket, which that middleware does not see,
calls it itself before it joins the :class:`~shared_autonomy.console.hub.Hub`.
"""

from __future__ import annotations

import asyncio
import json
from importlib import resources
from pathlib import Path

from fastapi import APIRouter, WebSocket, WebSocketDisconnect
from fastapi.responses import FileResponse, JSONResponse, Response

from .hub import Connection, Hub
from .page_state import blinded
from .security import (
    EXPERIMENTER,
    PARTICIPANT,
    POLICY_VIOLATION,
    ConsoleConfig,
    TokenBucket,
    authorize,
)

_STATIC = {
    "app.js": "text/javascript",
    "bars.js": "text/javascript",
    "dashboard.js": "text/javascript",
    "style.css": "text/css",
}

#: The report is self-contained: inline styles and embedded images, no scripts.
_REPORT_POLICY = (
    "default-src 'none'; style-src 'unsafe-inline'; img-src data: 'self'; frame-ancestors 'none'"
)


def refuse(status: int, reason: str) -> JSONResponse:
    """An HTTP error answer: ``{"error": reason}``."""
    return JSONResponse({"error": reason}, status_code=status)


def page_routes(settings: ConsoleConfig, hub: Hub) -> APIRouter:
    """``/``, ``/experimenter``, ``/static/{name}``, ``/api/state``,
    ``/api/experimenter/state`` and ``/report/{path}``."""
    router = APIRouter()

    @router.get("/")
    async def index() -> FileResponse:
        return FileResponse(_static("index.html"), media_type="text/html")

    @router.get("/experimenter")
    async def dashboard() -> FileResponse:
        return FileResponse(_static("dashboard.html"), media_type="text/html")

    @router.get("/static/{name}")
    async def static(name: str) -> Response:
        if name not in _STATIC:
            return refuse(404, f"no static file {name!r}")
        return FileResponse(_static(name), media_type=_STATIC[name])

    @router.get("/api/state")
    async def state() -> JSONResponse:
        return JSONResponse({**blinded(hub.operator.snapshot()), "control": hub.control()})

    @router.get("/api/experimenter/state")
    async def experimenter_state() -> JSONResponse:
        return JSONResponse({**hub.operator.snapshot(), "control": hub.control()})

    @router.get("/report/{path:path}")
    async def report(path: str) -> Response:
        return _report_file(settings.report_dir, path)

    return router


def socket_route(settings: ConsoleConfig, hub: Hub) -> APIRouter:
    """``/ws`` (the participant's page) and ``/ws/experimenter`` (the dashboard): authorize,
    join the hub, then read frames until the page goes away."""
    router = APIRouter()

    @router.websocket("/ws")
    async def ws(websocket: WebSocket) -> None:
        await _serve_socket(websocket, settings, hub, PARTICIPANT)

    @router.websocket("/ws/experimenter")
    async def ws_experimenter(websocket: WebSocket) -> None:
        await _serve_socket(websocket, settings, hub, EXPERIMENTER)

    return router


async def _serve_socket(websocket: WebSocket, settings: ConsoleConfig, hub: Hub, role: str) -> None:
    await websocket.accept()
    refusal = authorize(settings, websocket)
    if refusal is not None:
        await websocket.close(code=POLICY_VIOLATION, reason=refusal.close_reason)
        return
    conn = Connection(asyncio.Queue(), TokenBucket(settings.rate, settings.burst), role=role)
    hub.join(conn)
    pump = asyncio.create_task(_pump(websocket, conn))
    try:
        await _read(websocket, hub, conn)
    except WebSocketDisconnect:
        pass
    finally:
        conn.put(None)
        hub.leave(conn)
        await asyncio.gather(pump, return_exceptions=True)


def _static(name: str) -> Path:
    return Path(str(resources.files("shared_autonomy.console") / "static" / name))


def _report_file(folder: Path | None, path: str) -> Response:
    if folder is None:
        return refuse(404, "this console writes no report")
    if "\x00" in path:  # a NUL byte names no file (and os.stat raises on it)
        return refuse(404, "no report file with a NUL byte in its name")
    try:
        root = folder.resolve()
        target = (root / path).resolve()
        found = target.is_relative_to(root) and target.is_file()
    except (OSError, RuntimeError):  # a name too long for the file system, a symlink loop
        found = False
    if not found:
        return refuse(404, f"no report file {path[:80]!r} (yet)")
    response = FileResponse(target)
    response.headers["Content-Security-Policy"] = _REPORT_POLICY
    return response


async def _read(websocket: WebSocket, hub: Hub, conn: Connection) -> None:
    """Hand every frame to the hub until the peer disconnects."""
    while True:
        message = await websocket.receive()
        if message["type"] == "websocket.disconnect":
            return
        raw = message.get("text")
        if raw is None:
            raw = message.get("bytes") or b""
        hub.receive(conn, raw)


async def _pump(websocket: WebSocket, conn: Connection) -> None:
    """Send the connection's outbox in order (one writer per socket)."""
    while True:
        message = await conn.outbox.get()
        if message is None:
            return
        try:
            await websocket.send_text(json.dumps(message, allow_nan=False))
        except Exception:  # the peer went away; the receive loop sees the disconnect
            return
