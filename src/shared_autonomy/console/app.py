"""The console's web app: :func:`create_app` puts the security, the hub and the routes together.

- :mod:`.security` — :class:`ConsoleConfig`, the token, Host and Origin checks in one
  :func:`~shared_autonomy.console.security.authorize`, the security headers, the rate limit;
- :mod:`.hub` — the open sockets, who holds control, the socket protocol;
- :mod:`.routes` — the page, ``GET /api/state``, the report and the WebSocket;
- :mod:`.server` — :func:`bind` and :class:`ConsoleServer` (uvicorn on a bound socket).

The names the console's users import from here (``create_app``, ``ConsoleConfig``,
``ConsoleServer``, ``TokenBucket``, ``bind``, ``POLICY_VIOLATION``) stay importable from it.
"""

from __future__ import annotations

import asyncio
import threading
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import FastAPI
from starlette.datastructures import MutableHeaders
from starlette.requests import HTTPConnection
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from .hub import Hub
from .routes import page_routes, refuse, socket_route
from .security import POLICY_VIOLATION, ConsoleConfig, TokenBucket, authorize, harden
from .server import ConsoleServer, bind
from .web_operator import WebOperator

__all__ = [
    "POLICY_VIOLATION",
    "ConsoleConfig",
    "ConsoleServer",
    "TokenBucket",
    "bind",
    "create_app",
]


def create_app(
    operator: WebOperator,
    settings: ConsoleConfig,
    worker: threading.Thread | None = None,
) -> FastAPI:
    """The console app for ``operator``; ``worker`` (the participant's runs) starts with it."""
    hub = Hub(operator)

    @asynccontextmanager
    async def lifespan(_: FastAPI) -> AsyncIterator[None]:
        hub.loop = asyncio.get_running_loop()
        operator.subscribe(hub.listener)
        hub.publish(operator.snapshot())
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

    app.add_middleware(Guard, settings=settings)
    app.include_router(page_routes(settings, hub))
    app.include_router(socket_route(settings, hub))
    return app


class Guard:
    """Every HTTP request is authorized (:func:`~.security.authorize`) before a route sees it,
    and its answer gets the security headers (:func:`~.security.harden`).

    A plain ASGI middleware: Starlette's ``BaseHTTPMiddleware`` (``@app.middleware``) relays a
    response body through a stream that could end early on a file, and the page then waited
    for the rest of ``app.js`` ("Too little data for declared Content-Length").
    """

    def __init__(self, app: ASGIApp, settings: ConsoleConfig) -> None:
        self.app, self.settings = app, settings

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":  # the WebSocket authorizes itself (routes.socket_route)
            await self.app(scope, receive, send)
            return
        connection = HTTPConnection(scope)
        refusal = authorize(self.settings, connection)
        if refusal is not None:
            await refuse(refusal.status, refusal.reason)(scope, receive, send)
            return

        async def hardened(message: Message) -> None:
            if message["type"] == "http.response.start":
                harden(MutableHeaders(scope=message), self.settings, connection)
            await send(message)

        await self.app(scope, receive, hardened)
