"""Who operates: one connection, the newest of the tab holding control (a reload's new socket,
or a duplicated tab's copy, which carries the same tab id)."""

from __future__ import annotations

import asyncio
import json
from typing import Any

from shared_autonomy.console import WebOperator
from shared_autonomy.console.hub import Connection, Hub
from shared_autonomy.console.security import PARTICIPANT, TokenBucket
from shared_autonomy.env import load_layout


def _connect(hub: Hub, tab: str | None = None) -> Connection:
    conn = Connection(asyncio.Queue(), TokenBucket(1e9, 10**9), role=PARTICIPANT)
    hub.join(conn)
    if tab is not None:
        hub.receive(conn, json.dumps({"type": "hello", "client": tab}))
    return conn


def _last(conn: Connection, kind: str) -> dict[str, Any]:
    messages = []
    while not conn.outbox.empty():
        message = conn.outbox.get_nowait()
        assert message is not None
        messages.append(message)
    return [m for m in messages if m["type"] == kind][-1]


def _controls(conn: Connection) -> bool:
    return bool(_last(conn, "state")["you"]["control"])


def test_only_the_newest_socket_of_the_holding_tab_operates() -> None:
    hub = Hub(WebOperator(load_layout("lab")))
    first = _connect(hub, "tab-0123456789")
    assert _controls(first)
    copy = _connect(hub, "tab-0123456789")  # "Duplicate tab" copies the tab id
    assert _controls(copy) and not _controls(first)
    hub.receive(first, json.dumps({"type": "signals", "prompt": 1}))
    refused = _last(first, "refused")
    assert refused["reason"] == "another tab holds control: this tab only watches"
    other = _connect(hub, "tab-abcdefghij")
    assert not _controls(other)
    hub.leave(copy)  # the copy closed: the first socket of that tab operates again
    assert _controls(first) and not _controls(other)
    hub.leave(first)
    assert _last(other, "state")["control"]["held"] is False
    reloaded = _connect(hub, "tab-0123456789")  # a reload takes it back on its hello
    assert _controls(reloaded) and not _controls(other)
