"""Property tests of the console's boundary (issue 15's fuzz target, a few seconds each):
whatever a page or a dashboard sends, the hub answers every frame with ``accepted``,
``refused`` (with a reason) or ``pong`` and never raises; a refused frame changes nothing;
whatever path an HTTP client asks for, the console never answers 500."""

from __future__ import annotations

import asyncio
import json
import threading
import time
from typing import Any

import httpx
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from shared_autonomy.channels import Allowed, Moment, Prompt, WorldView
from shared_autonomy.console import WebOperator
from shared_autonomy.console.hub import Connection, Hub
from shared_autonomy.console.protocol import BUTTONS
from shared_autonomy.console.security import EXPERIMENTER, PARTICIPANT, TokenBucket
from shared_autonomy.env import load_layout
from shared_autonomy.errors import SharedAutonomyError
from shared_autonomy.operators.base import EpisodeStart

OPEN = "__open_prompt__"
WORLD = WorldView((0, 0), 0, 1, ((2, 2),), (0, 3), ((2, 2),), (True, True, True, False))
TYPES = ["hello", "signals", "take_control", "questionnaire", "proceed", "ping", "pause",
         "resume", "replay", "end_episode", "dance", ""]  # fmt: skip
FIELDS = ["type", "client", "prompt", "override", "rating", "direct_action", "run", "scores",
          "tlx", "comment", "extra"]  # fmt: skip

scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(2**70), max_value=2**70),
    st.floats(allow_nan=False, allow_infinity=False),
    st.text(max_size=20),
    st.sampled_from(["tab-0123456789", "Good", "\x00", "é" * 10]),
)
values = st.recursive(
    scalars,
    lambda inner: (
        st.lists(inner, max_size=6) | st.dictionaries(st.text(max_size=5), inner, max_size=3)
    ),
    max_leaves=12,
)
messages = st.fixed_dictionaries(
    {"type": st.sampled_from(TYPES)}, optional={f: values for f in FIELDS[1:]}
) | st.dictionaries(st.sampled_from(FIELDS), values, max_size=6)
answers = st.fixed_dictionaries(
    {"type": st.just("signals"), "prompt": st.just(OPEN)},
    optional={
        "override": st.booleans(),
        "rating": st.sampled_from([-1, 0, 1, 2]),
        "direct_action": st.sampled_from([None, 0, 1, 2, 3, 4]),
    },
)
"""Answers to the open prompt (its id put in when sent): some are accepted."""
frames = st.one_of(
    answers.map(json.dumps),
    messages.map(json.dumps),
    messages.map(lambda m: json.dumps(m).encode("utf-8")),
    st.text(max_size=60),
    st.binary(max_size=60),
    st.integers(1, 400).map(lambda n: "[" * n + "]" * n),
    st.just('{"type": "signals", "prompt": NaN}'),
)


class Console:
    """A hub over a real operator whose episode is under way with a proposal open."""

    def __init__(self) -> None:
        layout = load_layout("lab")
        self.op = WebOperator(layout, participant="F1", poll_s=0.005)
        self.op.begin_episode(EpisodeStart("EXP-5", 0, 0, ((2, 2),), (0, 3)))
        self.hub = Hub(self.op)
        self.op.subscribe(self.hub.publish)
        self.page = self.connect(PARTICIPANT)
        self.hub.receive(self.page, json.dumps({"type": "hello", "client": "fuzz-page-1"}))
        self.dashboard = self.connect(EXPERIMENTER)
        self.runner: threading.Thread | None = None
        self.errors: list[BaseException] = []
        self.open_prompt()

    def connect(self, role: str) -> Connection:
        conn = Connection(asyncio.Queue(), TokenBucket(1e9, 10**9), role=role)
        self.hub.join(conn)
        return conn

    def open_prompt(self) -> None:
        """Make sure a proposal is open (a previous frame may have answered or ended it)."""
        if self.op.snapshot()["prompt"] is not None:
            return
        if self.runner is not None:
            self.runner.join(5)
        if not self.op.snapshot()["in_episode"]:
            self.op.begin_episode(EpisodeStart("EXP-5", 0, 0, ((2, 2),), (0, 3)))
        shown = Prompt(
            Moment.PROPOSAL, Allowed(rating=True, override=True), WORLD, "EXP-5", 0, 0, proposal=2
        )

        def respond() -> None:
            try:
                self.op.respond(shown)
            except SharedAutonomyError:  # the dashboard replayed or ended the episode
                pass
            except BaseException as error:  # pragma: no cover - reported by the test
                self.errors.append(error)

        self.runner = threading.Thread(target=respond, daemon=True)
        self.runner.start()
        deadline = time.monotonic() + 5
        while self.op.snapshot()["prompt"] is None:
            assert time.monotonic() < deadline
            time.sleep(0.001)
        if self.op.snapshot()["paused"]:
            self.op.resume()

    def replies(self, conn: Connection) -> list[dict[str, Any]]:
        out = []
        while not conn.outbox.empty():
            message = conn.outbox.get_nowait()
            assert message is not None
            json.dumps(message, allow_nan=False)  # what the socket sends must be strict JSON
            out.append(message)
        return [m for m in out if m["type"] != "state"]


def test_every_frame_gets_one_answer_and_a_refused_one_changes_nothing() -> None:
    c = Console()

    @settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
    @given(frame=frames, by_dashboard=st.booleans())
    def check(frame: str | bytes, by_dashboard: bool) -> None:
        c.open_prompt()
        conn = c.dashboard if by_dashboard else c.page
        c.replies(c.page), c.replies(c.dashboard)
        before = c.op.snapshot()
        if isinstance(frame, str) and OPEN in frame:
            frame = frame.replace(json.dumps(OPEN), str(before["prompt"]["id"]))
        c.hub.receive(conn, frame)
        (reply,) = c.replies(conn)
        assert reply["type"] in ("accepted", "refused", "pong"), reply
        if reply["type"] == "refused":
            assert isinstance(reply["reason"], str) and reply["reason"]
            assert c.op.snapshot()["version"] == before["version"], (frame, reply)
        assert not c.errors

    check()
    c.op.close()


def test_every_button_press_is_answered_or_refused_with_a_reason() -> None:
    c = Console()
    for name in [*BUTTONS, "Jump", "", "\x00"] * 3:
        c.open_prompt()
        reason = c.op.press(name)
        assert reason is None or (isinstance(reason, str) and reason)
    assert not c.errors
    c.op.close()


paths = st.one_of(
    st.text(max_size=40).map(lambda t: "/" + t),
    st.sampled_from(["/report/", "/static/", "/experimenter", "/api/", "/ws"]).flatmap(
        lambda head: st.text(max_size=20).map(lambda t: head + t)
    ),
    st.sampled_from(
        [
            "/report/%00",
            "/report/..%2f..%2fetc%2fpasswd",
            "/static/%2e%2e/x",
            "/%ff%fe",
            "/report/" + "a/" * 200,
            "/api/state?token=\x00",
        ]
    ),
)


def test_no_path_answers_500(make_console: Any) -> None:
    settings_ = make_console("EXP-1").settings
    url = f"http://127.0.0.1:{settings_.port}"

    @settings(max_examples=60, deadline=None)
    @given(path=paths, experimenter=st.booleans(), method=st.sampled_from(["GET", "POST", "HEAD"]))
    def check(path: str, experimenter: bool, method: str) -> None:
        token = settings_.experimenter_token if experimenter else settings_.token
        try:
            answer = httpx.request(
                method, url + path, headers={"X-Console-Token": token}, timeout=10
            )
        except (httpx.InvalidURL, httpx.UnsupportedProtocol, UnicodeEncodeError):
            return  # the client cannot even send it
        assert answer.status_code < 500, (path, answer.status_code, answer.text[:200])

    check()
