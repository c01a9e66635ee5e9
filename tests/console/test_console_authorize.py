"""``authorize``: the one token, Host and Origin check of HTTP requests and WebSockets."""

from __future__ import annotations

import pytest
from starlette.requests import HTTPConnection

from shared_autonomy.console.security import (
    EXPERIMENTER,
    LOOPBACK,
    PARTICIPANT,
    ConsoleConfig,
    Refusal,
    authorize,
    role_of,
)

TOKEN = "0123456789abcdef-token"
EXPERIMENTER_TOKEN = "fedcba9876543210-token"
SETTINGS = ConsoleConfig(port=8765, token=TOKEN, experimenter_token=EXPERIMENTER_TOKEN)
OWN = "http://127.0.0.1:8765"


def connection(
    kind: str = "http",
    host: str | None = "127.0.0.1:8765",
    origin: str | None = None,
    query: str = "",
    path: str = "/",
    **headers: str,
) -> HTTPConnection:
    pairs = {"host": host, "origin": origin, **{k.replace("_", "-"): v for k, v in headers.items()}}
    raw = [(k.encode(), v.encode()) for k, v in pairs.items() if v is not None]
    scope = {"type": kind, "path": path, "headers": raw, "query_string": query.encode()}
    return HTTPConnection(scope)


@pytest.mark.parametrize(
    "request_",
    [
        connection(query=f"token={TOKEN}"),
        connection(x_console_token=TOKEN),
        connection(authorization=f"Bearer {TOKEN}"),
        connection(cookie=f"{SETTINGS.cookie}={TOKEN}"),
        connection(host="localhost:8765", origin="http://localhost:8765", x_console_token=TOKEN),
        connection("websocket", origin=OWN, query=f"token={TOKEN}"),
    ],
)
def test_the_token_anywhere_it_may_be_is_enough(request_: HTTPConnection) -> None:
    assert authorize(SETTINGS, request_) is None


def test_refusals_name_the_check_in_each_transports_words() -> None:
    wrong = authorize(SETTINGS, connection(query=f"token={TOKEN}x"))
    assert wrong is not None and wrong.status == 401
    assert wrong.reason.startswith("the session token is missing or wrong")
    assert wrong.close_reason == "session token missing or wrong"
    assert authorize(SETTINGS, connection(host="evil.example:80", x_console_token=TOKEN)) == (
        Refusal(
            403,
            "host 'evil.example:80' is not this console's address",
            "host is not this console's address",
        )
    )
    foreign = authorize(SETTINGS, connection(origin="http://evil.example", x_console_token=TOKEN))
    assert foreign is not None and foreign.status == 403
    assert foreign.reason == "origin 'http://evil.example' is not this console's own"


def test_a_websocket_must_say_its_origin_an_http_request_need_not() -> None:
    assert authorize(SETTINGS, connection("http", x_console_token=TOKEN)) is None
    refused = authorize(SETTINGS, connection("websocket", x_console_token=TOKEN))
    assert refused is not None and refused.close_reason == "origin is not this console's own"
    # the Host is checked before the token: a rebinding page learns nothing about the token
    rebound = authorize(SETTINGS, connection("websocket", host="evil.example:8765"))
    assert rebound is not None and rebound.close_reason == "host is not this console's address"


def test_loopback_console_answers_to_every_loopback_name() -> None:
    for name in LOOPBACK:
        host = f"[{name}]:8765" if ":" in name else f"{name}:8765"
        assert authorize(SETTINGS, connection(host=host, x_console_token=TOKEN)) is None


def test_each_role_opens_its_own_paths_only() -> None:
    """The participant's token opens the blinded page, never the dashboard or the report; the
    experimenter's opens those, never the participant's page (which has its own cookie)."""
    assert (role_of("/"), role_of("/ws"), role_of("/api/state")) == (PARTICIPANT,) * 3
    experimenter = ("/experimenter", "/ws/experimenter", "/api/experimenter/state", "/report/x")
    assert {role_of(path) for path in experimenter} == {EXPERIMENTER}
    for path in experimenter:
        refused = authorize(SETTINGS, connection(path=path, x_console_token=TOKEN))
        assert refused is not None and refused.status == 401, path
        assert refused.reason.startswith("the experimenter's token is missing or wrong")
        dashboard = connection(path=path, x_console_token=EXPERIMENTER_TOKEN)
        assert authorize(SETTINGS, dashboard) is None
    cookie = f"{SETTINGS.cookie_of(EXPERIMENTER)}={EXPERIMENTER_TOKEN}"
    assert authorize(SETTINGS, connection(path="/experimenter", cookie=cookie)) is None
    assert authorize(SETTINGS, connection(path="/", cookie=cookie)) is not None
    for path in ("/", "/ws", "/api/state"):
        assert authorize(SETTINGS, connection(path=path, x_console_token=EXPERIMENTER_TOKEN))
    for token in (TOKEN, EXPERIMENTER_TOKEN):  # the page files hold nothing of the study
        assert authorize(SETTINGS, connection(path="/static/app.js", x_console_token=token)) is None


def test_the_two_tokens_must_differ() -> None:
    with pytest.raises(ValueError, match="tokens are equal"):
        ConsoleConfig(token=TOKEN, experimenter_token=TOKEN)


def test_the_listening_socket_names_tcp_so_accepted_connections_get_nodelay() -> None:
    """asyncio sets TCP_NODELAY only on sockets whose protocol is IPPROTO_TCP; without it an
    answer's acknowledgement and the next prompt were held ~40 ms by Nagle's algorithm."""
    import socket

    from shared_autonomy.console.server import bind

    listening = bind("127.0.0.1", 0)
    try:
        assert listening.proto == socket.IPPROTO_TCP
        client = socket.create_connection(listening.getsockname()[:2])
        accepted, _ = listening.accept()
        with client, accepted:
            assert accepted.proto == socket.IPPROTO_TCP
    finally:
        listening.close()
