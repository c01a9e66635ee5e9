"""Token, Host and Origin checks on HTTP and the WebSocket; the state API (no browser)."""

from __future__ import annotations

import json
import time
from typing import Any

import httpx
import pytest
from console_kit import api_state
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from shared_autonomy.console import Console


def base(console: Console) -> str:
    return f"http://127.0.0.1:{console.settings.port}"


def test_every_http_request_needs_the_token(make_console) -> None:  # type: ignore[no-untyped-def]
    console = make_console("EXP-5")
    token = console.settings.token
    for path in ("/", "/api/state", "/static/app.js", "/report/report.html", "/experimenter"):
        missing = httpx.get(base(console) + path)
        assert missing.status_code == 401, path
        assert "token is missing or wrong" in missing.json()["error"]
        assert httpx.get(base(console) + path, params={"token": token + "x"}).status_code == 401
    for path in ("/report/report.html", "/experimenter", "/api/experimenter/state"):
        blind = httpx.get(base(console) + path, params={"token": token})
        assert blind.status_code == 401, path  # the participant's token opens no dashboard
        assert "experimenter's token" in blind.json()["error"]
    dashboard = httpx.get(console.settings.experimenter_url)
    assert dashboard.status_code == 200 and "Experimenter's dashboard" in dashboard.text
    assert dashboard.cookies.get(console.settings.cookie_of("experimenter")) == (
        console.settings.experimenter_token
    )
    assert console.settings.cookie not in dashboard.cookies
    assert httpx.get(base(console) + "/api/state", params={"token": token}).status_code == 200
    bearer = {"Authorization": f"Bearer {token}"}
    assert httpx.get(base(console) + "/static/style.css", headers=bearer).status_code == 200
    page = httpx.get(console.url)
    assert page.status_code == 200 and "<title>Shared autonomy" in page.text
    cookie = page.cookies.get(console.settings.cookie)
    assert cookie == token
    assert page.headers["content-security-policy"].startswith("default-src 'none'")
    with_cookie = httpx.get(
        base(console) + "/static/app.js", cookies={console.settings.cookie: token}
    )
    assert with_cookie.status_code == 200
    assert with_cookie.headers["content-type"].startswith("text/javascript")


def test_foreign_host_or_origin_is_refused(make_console) -> None:  # type: ignore[no-untyped-def]
    console = make_console("EXP-5")
    headers = {"X-Console-Token": console.settings.token}
    rebound = httpx.get(
        base(console) + "/api/state", headers={**headers, "Host": "evil.example:80"}
    )
    assert rebound.status_code == 403 and "is not this console's address" in rebound.json()["error"]
    foreign = httpx.get(
        base(console) + "/api/state", headers={**headers, "Origin": "http://evil.example"}
    )
    assert foreign.status_code == 403 and "is not this console's own" in foreign.json()["error"]
    own = f"http://127.0.0.1:{console.settings.port}"
    assert httpx.get(base(console) + "/api/state", headers={**headers, "Origin": own}).is_success
    experimenter = {"X-Console-Token": console.settings.experimenter_token}
    outside = httpx.get(base(console) + "/report/../../etc/passwd", headers=experimenter)
    assert outside.status_code in (401, 404) and "root:" not in outside.text
    nul = httpx.get(base(console) + "/report/report%00.html", headers=experimenter)
    assert nul.status_code == 404 and "NUL byte" in nul.json()["error"]
    long = httpx.get(base(console) + "/report/" + "a" * 5000, headers=experimenter)
    assert long.status_code == 404 and "no report file" in long.json()["error"]  # was a 500


def test_api_state_reports_world_proposal_experiment_and_counters(make_console) -> None:  # type: ignore[no-untyped-def]
    console = make_console("EXP-1")
    state = api_state(console)
    for _ in range(500):  # the runner thread opens its first prompt
        if state["prompt"] is not None:
            break
        time.sleep(0.02)
        state = api_state(console)
    assert state["experiment"] == "EXP-1" and state["lh_step"] == 0 and "episode" not in state
    assert state["world"]["cell"] == [0, 0] and state["world"]["carried"] == 0
    assert state["world"]["remaining"] == [[2, 2], [1, -3]]
    assert state["prompt"]["moment"] == "proposal"  # EXP-1 has no plan-start window
    assert state["proposal"]["action"] == state["prompt"]["proposal"]
    assert state["proposal"]["proposed_by"] == "autonomy"
    assert state["counters"] == {
        "n_steps": 0,
        "n_overrides": 0,
        "n_positive": 0,
        "n_negative": 0,
        "n_direct": 0,
        "n_shown": 0,
    }
    assert state["progress"]["experiment"] == "EXP-1" and state["progress"]["episodes"] == 1
    assert state["control"] == {"held": False, "tabs": 0}


def ws_url(console: Console, token: str) -> str:
    return f"ws://127.0.0.1:{console.settings.port}/ws?token={token}"


def close_code(url: str, origin: str | None) -> int | None:
    kwargs = {} if origin is None else {"origin": origin}
    with (
        connect(url, open_timeout=10, **kwargs) as socket,  # type: ignore[arg-type]
        pytest.raises(ConnectionClosed) as closed,
    ):
        socket.recv(timeout=10)
    assert closed.value.rcvd is not None
    return closed.value.rcvd.code


def _next_reply(socket: Any) -> dict[str, Any]:
    """The next message that is not a state broadcast (the hub pushes state whenever the
    session moves, e.g. when the first episode begins, so one may arrive before the reply)."""
    for _ in range(20):
        message: dict[str, Any] = json.loads(socket.recv(timeout=10))
        if message["type"] != "state":
            return message
    raise AssertionError("no reply after 20 state broadcasts")


def test_websocket_with_wrong_token_or_foreign_origin_is_closed_1008(make_console) -> None:  # type: ignore[no-untyped-def]
    console = make_console("EXP-5")
    own = f"http://127.0.0.1:{console.settings.port}"
    token = console.settings.token
    assert close_code(ws_url(console, "wrong-token-0123456789"), own) == 1008
    assert close_code(ws_url(console, token), "http://evil.example") == 1008
    assert close_code(ws_url(console, token), None) == 1008  # a socket must say its origin
    with connect(ws_url(console, token), origin=own, open_timeout=10) as socket:  # type: ignore[arg-type]
        first = json.loads(socket.recv(timeout=10))
        assert first["type"] == "state"
        assert first["you"] == {
            "control": False,
            "why": "connecting: this tab has not said hello yet",
            "greeted": False,
        }
        socket.send(json.dumps({"type": "signals", "prompt": 1}))
        refused = _next_reply(socket)
        assert refused == {
            "type": "refused",
            "request": "signals",
            "reason": "send hello first: the console does not know this tab yet",
        }
        socket.send("[" * 1000 + "]" * 1000)  # deep, yet within the size cap: refused unread
        deep = _next_reply(socket)
        assert deep["type"] == "refused" and "deeper than 8" in deep["reason"]
        socket.send(json.dumps({"type": "hello", "client": "python-client-1"}))
        while True:
            message = json.loads(socket.recv(timeout=10))
            if message["type"] == "state" and message["you"]["control"]:
                break
        assert message["you"]["greeted"] is True
        assert message["control"] == {"held": True, "tabs": 1}
