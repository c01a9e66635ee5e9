"""Serving the console: a bound listening socket and uvicorn on it, foreground or background.

The socket is bound before the app is built (:func:`bind`), so that port 0 becomes a real
port the settings, the token cookie and the printed URL all name.
"""

from __future__ import annotations

import socket
import threading
import time

from fastapi import FastAPI

from shared_autonomy.errors import ConfigError


def bind(host: str, port: int) -> socket.socket:
    """A listening TCP socket on ``host:port`` (port 0: a free one).

    It is made with ``IPPROTO_TCP`` named: the connections it accepts inherit the protocol,
    and asyncio turns Nagle's algorithm off (``TCP_NODELAY``) only on sockets that name it.
    With Nagle on, the prompt that follows an answer's acknowledgement waited for the page's
    delayed ACK, ~40 ms (``bench/console_clicks.py``).
    """
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM, socket.IPPROTO_TCP)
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
