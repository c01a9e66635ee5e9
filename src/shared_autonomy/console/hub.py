"""The connection hub: the open sockets, which tab holds control, and what each message does.

The hub lives on the server's event loop. The operator's thread hands it every new snapshot
(:meth:`Hub.listener`), and it queues a ``state`` message for every socket; what a socket
sends is rate-limited, parsed against the schema (:mod:`shared_autonomy.console.protocol`),
checked against who holds control and handed to the operator, which checks it against the
open prompt. A refusal comes back with its reason and changes nothing. One tab holds control
(the first to say hello, kept across its reloads), and one socket of it operates: its newest
(a reload's, or a duplicated tab's copy, which has the same tab id); the others watch.

A socket has a role (:data:`~shared_autonomy.console.security.PARTICIPANT` on ``/ws``,
:data:`~shared_autonomy.console.security.EXPERIMENTER` on ``/ws/experimenter``). The
participant's sockets get the blinded snapshot
(:func:`~shared_autonomy.console.page_state.blinded`); the experimenter's get the full one and
may send only ``pause``, ``resume``, ``replay``, ``end_episode``, ``proceed`` and ``ping``
(they never answer a prompt, and never hold the participant's control).

Socket protocol (JSON text frames). From the page::

    {"type": "hello", "client": "<tab id>"}              first, on every (re)connection
    {"type": "signals", "prompt": 7, "override": false,   the answer to prompt 7; all empty
     "rating": 1, "direct_action": null}                  is Continue
    {"type": "questionnaire", "run": 3, "scores": [6, 5, 7, 6, 5]}
    {"type": "take_control"}                              when no tab holds control
    {"type": "proceed"}                                   Continue at the gate
    {"type": "ping"}

From the dashboard: ``{"type": "pause" | "resume" | "replay" | "end_episode" | "proceed"}``.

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
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from typing import Any

from shared_autonomy.channels import Signals

from .page_state import blinded
from .protocol import (
    EXPERIMENTER_ONLY,
    ClientMessage,
    HelloMessage,
    QuestionnaireMessage,
    SignalsMessage,
    parse_message,
)
from .security import EXPERIMENTER, PARTICIPANT, TokenBucket
from .web_operator import Snapshot, WebOperator

Outgoing = dict[str, Any]
"""A message to a page, as JSON values (``None`` in an outbox ends its sender)."""


@dataclass(eq=False)
class Connection:
    """One open socket: what waits to be sent, its rate limit, the tab it said it is."""

    outbox: asyncio.Queue[Outgoing | None]
    bucket: TokenBucket
    client: str | None = None
    """The tab id of its hello (``None`` until then)."""
    role: str = PARTICIPANT
    """Whose socket it is: the participant's page or the experimenter's dashboard."""
    dropped: int = 0
    """Messages dropped for flooding."""
    last_flood_notice: float = -1e9

    def put(self, message: Outgoing | None) -> None:
        """Queue ``message`` for the socket (``None`` ends the sender)."""
        self.outbox.put_nowait(message)


class Hub:
    """The event loop's side: connections, who holds control, the latest snapshot."""

    def __init__(self, operator: WebOperator) -> None:
        self.operator = operator
        self.connections: list[Connection] = []
        self.holding: Connection | None = None
        """The one connection that operates: the newest of the tab that holds control (a
        reloaded tab's new socket takes it from its old one; so does a duplicated tab, whose
        copy has the same tab id: the other one then watches)."""
        self.latest: Snapshot = operator.snapshot()
        self.latest_blind: Snapshot = blinded(self.latest)
        self.loop: asyncio.AbstractEventLoop | None = None

    # ------------------------------------------------------------------ state to the pages

    def listener(self, snapshot: Snapshot) -> None:
        """Operator subscriber: hand the snapshot to the event loop (any thread)."""
        loop = self.loop
        if loop is not None and not loop.is_closed():
            loop.call_soon_threadsafe(self.publish, snapshot)

    def publish(self, snapshot: Snapshot) -> None:
        if snapshot["version"] < self.latest["version"]:
            return
        self.latest = snapshot
        self.latest_blind = blinded(snapshot)
        self.broadcast()

    def broadcast(self) -> None:
        for conn in self.connections:
            conn.put(self.state_message(conn))

    def state_message(self, conn: Connection) -> Outgoing:
        if conn.role == EXPERIMENTER:
            return {"type": "state", "state": self.latest, "control": self.control()}
        return {
            "type": "state",
            "state": self.latest_blind,
            "you": {
                "control": self._holds(conn),
                "why": self._why_not(conn),
                "greeted": conn.client is not None,
            },
            "control": self.control(),
        }

    def control(self) -> dict[str, Any]:
        """Whether a participant's tab holds control, and how many are open."""
        tabs = sum(1 for c in self.connections if c.role == PARTICIPANT)
        return {"held": self.holding is not None, "tabs": tabs}

    def _holds(self, conn: Connection) -> bool:
        return conn is self.holding

    def _why_not(self, conn: Connection) -> str:
        """Why ``conn`` cannot operate ("" when it holds control)."""
        if self._holds(conn):
            return ""
        if conn.client is None:
            return "connecting: this tab has not said hello yet"
        if self.holding is None:
            return "no tab holds control: press Take control to operate from this tab"
        return "another tab holds control: this tab only watches"

    # ------------------------------------------------------------------ connections

    def join(self, conn: Connection) -> None:
        """A socket was accepted: it gets the state at once."""
        self.connections.append(conn)
        conn.put(self.state_message(conn))

    def hello(self, conn: Connection, client: str) -> str | None:
        if conn.client is not None and conn.client != client:
            return "this connection already said hello as another tab"
        conn.client = client
        if self.holding is None or self.holding.client == client:
            self.holding = conn
        self.broadcast()
        return None

    def take_control(self, conn: Connection) -> str | None:
        if self._holds(conn):
            return None
        if self.holding is not None:
            return "another tab holds control: close it (or let it disconnect) first"
        self.holding = conn
        self.broadcast()
        return None

    def leave(self, conn: Connection) -> None:
        if conn in self.connections:
            self.connections.remove(conn)
        if conn is self.holding:  # another socket of the same tab operates on, if one is open
            same = [c for c in self.connections if c.client == conn.client]
            self.holding = same[-1] if same else None  # else a reload takes it on its hello
        self.broadcast()

    # ------------------------------------------------------------------ from the pages

    def receive(self, conn: Connection, raw: str | bytes) -> None:
        """Act on one frame from ``conn`` and queue the answer (accepted, refused or pong)."""
        if not conn.bucket.take():
            _flooded(conn)
            return
        message = parse_message(raw)
        if isinstance(message, str):
            conn.put({"type": "refused", "request": None, "reason": message})
            return
        if message.type == "ping":
            conn.put({"type": "pong"})
            return
        reason = self._act(conn, message)
        if reason is None:
            conn.put({"type": "accepted", "request": message.type})
        else:
            conn.put({"type": "refused", "request": message.type, "reason": reason})

    def _act(self, conn: Connection, message: ClientMessage) -> str | None:
        """Do what ``message`` asks if this tab may; return the reason if refused."""
        if conn.role == EXPERIMENTER:
            return self._experimenter(message)
        if message.type in EXPERIMENTER_ONLY:
            return f"only the experimenter's dashboard can send {message.type!r}"
        if isinstance(message, HelloMessage):
            return self.hello(conn, message.client)
        if conn.client is None:
            return "send hello first: the console does not know this tab yet"
        if message.type == "take_control":
            return self.take_control(conn)
        if not self._holds(conn):
            return self._why_not(conn)
        if isinstance(message, SignalsMessage):
            signals = Signals(message.override, message.rating, message.direct_action)
            return self.operator.submit(message.prompt, signals)
        if message.type == "proceed":
            return self.operator.proceed("participant")
        if isinstance(message, QuestionnaireMessage):
            tlx = None if message.tlx is None else list(message.tlx)
            return self.operator.submit_questionnaire(
                message.run, list(message.scores), tlx, message.comment
            )
        return f"unhandled message type {message.type!r}"  # pragma: no cover - schema forbids

    def _experimenter(self, message: ClientMessage) -> str | None:
        """What the dashboard may do: pause, resume, replay or end the episode, Continue."""
        operator = self.operator
        actions: dict[str, Callable[[], str | None]] = {
            "pause": operator.pause,
            "resume": operator.resume,
            "replay": operator.replay_episode,
            "end_episode": operator.end_episode_now,
            "proceed": partial(operator.proceed, "experimenter"),
        }
        act = actions.get(message.type)
        if act is None:
            return (
                f"the dashboard does not send {message.type!r}: it watches the participant "
                "and can pause, resume, replay or end the episode, or Continue at the gate"
            )
        return act()


def _flooded(conn: Connection) -> None:
    """Count a dropped message; tell the page at most once a second."""
    conn.dropped += 1
    now = time.monotonic()
    if now - conn.last_flood_notice >= 1.0:
        conn.last_flood_notice = now
        conn.put(
            {
                "type": "refused",
                "request": None,
                "reason": f"too many messages: at most {conn.bucket.describe()} per second; "
                f"{conn.dropped} dropped so far",
            }
        )
