"""Who may use the console: its settings, the session tokens, Host and Origin, the rate limit.

The console drives a robot and writes a study, so:

- a random token per ``serve`` (``secrets.token_urlsafe``) is required on every request: the
  ``token`` query parameter, an ``X-Console-Token`` or ``Authorization: Bearer`` header, or the
  cookie the page gets when opened with ``?token=`` (``HttpOnly``, ``SameSite=Strict``); without
  it HTTP answers 401 and the WebSocket is closed with 1008 (policy violation);
- there are two tokens, one per role (:func:`role_of`): the participant's opens the blinded
  page (``/``, ``/ws``, ``/api/state``); the experimenter's opens the dashboard
  (``/experimenter``, ``/ws/experimenter``, ``/api/experimenter/state``) and the report
  (``/report/``). Neither opens the other's; the page files (``/static/``) take either;
- the ``Host`` must be the console's own address (no DNS rebinding), and an ``Origin``, which a
  WebSocket must always carry, must be the console's own origin (403 / 1008 otherwise);
- each socket connection has a :class:`TokenBucket`; a flood beyond it is dropped with a reason.

:func:`authorize` makes the token, Host and Origin checks, once, for every HTTP request and
every WebSocket; :func:`harden` adds the security headers to an HTTP answer.

>>> settings = ConsoleConfig(port=8765, token="0123456789abcdef")
>>> settings.host_allowed("localhost:8765"), settings.host_allowed("evil.example:8765")
(True, False)
>>> settings.url
'http://127.0.0.1:8765/?token=0123456789abcdef'
>>> role_of("/report/report.html"), role_of("/ws"), role_of("/static/app.js")
('experimenter', 'participant', None)
"""

from __future__ import annotations

import secrets
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import quote

from starlette.datastructures import MutableHeaders
from starlette.requests import HTTPConnection
from starlette.responses import Response

from shared_autonomy.errors import ConfigError

POLICY_VIOLATION = 1008
"""WebSocket close code for a refused connection (RFC 6455 §7.4.1)."""

LOOPBACK = ("127.0.0.1", "localhost", "::1")
"""Addresses that reach only this machine (binding elsewhere exposes the console)."""
_ANY = ("0.0.0.0", "::", "")

PARTICIPANT, EXPERIMENTER = "participant", "experimenter"
"""The console's two roles, each with its own token (:func:`role_of`)."""

_EXPERIMENTER_PAGES = ("/experimenter", "/ws/experimenter")
_EXPERIMENTER_PREFIXES = ("/api/experimenter/", "/report/")


def role_of(path: str) -> str | None:
    """Whose token ``path`` needs: the experimenter's (the dashboard, its socket and state, the
    report), the participant's (the page, its socket and state), or either (``None``: the
    page files, which hold nothing of the study)."""
    if path.startswith("/static/"):
        return None
    if path in _EXPERIMENTER_PAGES or path.startswith(_EXPERIMENTER_PREFIXES):
        return EXPERIMENTER
    return PARTICIPANT


@dataclass(frozen=True)
class ConsoleConfig:
    """How the console serves (defaults: loopback only, a fresh token)."""

    host: str = "127.0.0.1"
    """Address to bind; anything but loopback exposes the console to the network."""
    port: int = 8765
    """TCP port (the bound one when 0 was asked)."""
    token: str = field(default_factory=lambda: secrets.token_urlsafe(24))
    """The participant's session token (the blinded page)."""
    experimenter_token: str = field(default_factory=lambda: secrets.token_urlsafe(24))
    """The experimenter's token (the dashboard and the report)."""
    rate: float = 20.0
    """Messages per second a connection may send on average (token bucket refill)."""
    burst: int = 40
    """Messages a connection may send at once (token bucket size)."""
    report_dir: Path | None = None
    """Folder of the analysis report (``report.html``), served under ``/report/``."""

    def __post_init__(self) -> None:
        if len(self.token) < 16 or len(self.experimenter_token) < 16:
            raise ConfigError("console tokens must be at least 16 characters")
        if self.token == self.experimenter_token:
            raise ConfigError(
                "the participant's and the experimenter's console tokens are equal: give two"
            )
        if self.rate <= 0 or self.burst < 1:
            raise ConfigError(f"rate = {self.rate}, burst = {self.burst} must be positive")

    @property
    def cookie(self) -> str:
        """Name of the participant's token cookie (per port: cookies do not tell ports apart)."""
        return f"sa_console_{self.port}"

    def cookie_of(self, role: str) -> str:
        """Name of ``role``'s token cookie."""
        return self.cookie if role == PARTICIPANT else f"sa_experimenter_{self.port}"

    def token_of(self, role: str) -> str:
        """``role``'s token."""
        return self.token if role == PARTICIPANT else self.experimenter_token

    @property
    def url(self) -> str:
        """The participant's address to open, token included."""
        return f"{self._origin}/?token={quote(self.token)}"

    @property
    def experimenter_url(self) -> str:
        """The experimenter's dashboard, token included."""
        return f"{self._origin}/experimenter?token={quote(self.experimenter_token)}"

    @property
    def _origin(self) -> str:
        host = self.host
        if host in _ANY:
            host = "127.0.0.1"
        elif ":" in host:
            host = f"[{host}]"
        return f"http://{host}:{self.port}"

    def host_allowed(self, header: str | None) -> bool:
        """Whether a ``Host`` header names this console (any host when bound to all)."""
        if header is None:
            return False
        if self.host in _ANY:
            return True
        names = LOOPBACK if self.host in LOOPBACK else (self.host,)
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

    def describe(self) -> str:
        """The limit in words, for the message that tells a flooding page what was dropped."""
        return f"{self.rate:g} (bursts of {self.burst:g})"


@dataclass(frozen=True)
class Refusal:
    """Why a request or a socket is refused, in the words each transport answers with."""

    status: int
    """HTTP status: 403 (foreign Host or Origin) or 401 (token)."""
    reason: str
    """The HTTP answer's ``error``."""
    close_reason: str
    """The WebSocket close frame's reason (short: a close reason holds at most 123 bytes)."""


_TOKEN_REFUSALS = {
    PARTICIPANT: Refusal(
        401,
        "the session token is missing or wrong: open the URL that "
        "`shared-autonomy serve` printed (it ends in ?token=…)",
        "session token missing or wrong",
    ),
    EXPERIMENTER: Refusal(
        401,
        "the experimenter's token is missing or wrong: open the dashboard URL that "
        "`shared-autonomy serve` printed (it ends in /experimenter?token=…)",
        "experimenter token missing or wrong",
    ),
}


def authorize(settings: ConsoleConfig, connection: HTTPConnection) -> Refusal | None:
    """Check ``connection`` (an HTTP request or a WebSocket) against ``settings``.

    Returns ``None`` when the Host is the console's, the Origin its own (required of a
    WebSocket: a browser always sends one, so a missing one is not a browser of this page)
    and the token of the path's role (:func:`role_of`) right; otherwise the first check that
    failed.
    """
    headers = connection.headers
    host, origin = headers.get("host"), headers.get("origin")
    if not settings.host_allowed(host):
        brief = "host is not this console's address"
        return Refusal(403, f"host {host!r} is not this console's address", brief)
    socket = connection.scope["type"] == "websocket"
    if (socket or origin is not None) and not settings.origin_allowed(origin, host):
        brief = "origin is not this console's own"
        return Refusal(403, f"origin {origin!r} is not this console's own", brief)
    role = role_of(connection.scope["path"])
    roles = (PARTICIPANT, EXPERIMENTER) if role is None else (role,)
    if not any(_token_ok(settings, r, _token_of(settings, connection, r)) for r in roles):
        return _TOKEN_REFUSALS[role or PARTICIPANT]
    return None


def _token_of(settings: ConsoleConfig, connection: HTTPConnection, role: str) -> str | None:
    headers = connection.headers
    auth = headers.get("authorization", "")
    bearer = auth[7:].strip() if auth.lower().startswith("bearer ") else None
    token: str | None = (
        connection.query_params.get("token")
        or headers.get("x-console-token")
        or bearer
        or connection.cookies.get(settings.cookie_of(role))
    )
    return token


def _token_ok(settings: ConsoleConfig, role: str, token: str | None) -> bool:
    return token is not None and secrets.compare_digest(
        token.encode("utf-8", "replace"), settings.token_of(role).encode("utf-8")
    )


def harden(headers: MutableHeaders, settings: ConsoleConfig, connection: HTTPConnection) -> None:
    """Add the security headers to the ``headers`` of an authorized request's response.

    The page's own Content-Security-Policy unless the route set one (the report does); the
    token cookie when the page was opened with ``?token=`` (later requests carry the cookie).
    """
    headers["Cache-Control"] = "no-store"
    headers["X-Content-Type-Options"] = "nosniff"
    headers["Referrer-Policy"] = "no-referrer"
    headers["X-Frame-Options"] = "DENY"
    if "content-security-policy" not in headers:
        host = connection.headers.get("host")
        headers["Content-Security-Policy"] = (
            "default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' data:; "
            f"connect-src 'self' ws://{host}; base-uri 'none'; form-action 'none'; "
            "frame-ancestors 'none'"
        )
    role = role_of(connection.scope["path"])
    if role is not None and connection.query_params.get("token"):
        cookie = Response()  # starlette words the Set-Cookie header
        cookie.set_cookie(
            settings.cookie_of(role),
            settings.token_of(role),
            httponly=True,
            samesite="strict",
            path="/",
        )
        headers.append("set-cookie", cookie.headers["set-cookie"])
