"""``WebOperator.press``: the controller's buttons composed into answers as the page composes
them (what a controller on ROS answers through), gated by the same button states."""

from __future__ import annotations

import threading
import time

import pytest

from shared_autonomy.channels import Allowed, Moment, Prompt, Signals, WorldView
from shared_autonomy.console import WebOperator
from shared_autonomy.env import load_layout
from shared_autonomy.operators.base import EpisodeStart

WORLD = WorldView((0, 0), 0, 1, ((2, 2),), (0, 3), ((2, 2),), (True, True, True, False))


def prompt(moment: Moment, experiment: str = "EXP-5", **fields: object) -> Prompt:
    allowed = {
        Moment.PROPOSAL: Allowed(rating=True, override=True),
        Moment.PLAN_START: Allowed(direct=True),
        Moment.AFTER_OVERRIDE: Allowed(direct=True),
    }[moment]
    return Prompt(moment, allowed, WORLD, experiment, 0, 0, **fields)  # type: ignore[arg-type]


class Asked(threading.Thread):
    """``respond(prompt)`` in the runner's place; keeps the answer."""

    def __init__(self, op: WebOperator, shown: Prompt) -> None:
        super().__init__(daemon=True)
        self.op, self.shown = op, shown
        self.answer: Signals | None = None

    def run(self) -> None:
        self.answer = self.op.respond(self.shown)

    def opened(self) -> Asked:
        self.start()
        deadline = time.monotonic() + 10
        while self.op.snapshot()["prompt"] is None:
            assert time.monotonic() < deadline
            time.sleep(0.002)
        return self

    def result(self) -> Signals | None:
        self.join(10)
        return self.answer


@pytest.fixture
def op() -> WebOperator:
    operator = WebOperator(load_layout("lab"), participant="P1", poll_s=0.01)
    start = EpisodeStart("EXP-5", 0, 0, ((2, 2),), (0, 3))
    operator.begin_episode(start)
    return operator


@pytest.mark.parametrize(
    ("presses", "expected"),
    [
        (["Good"], Signals(rating=1)),
        (["Bad"], Signals(rating=-1)),  # one press, as Good: the action runs
        (["Override"], Signals(override=True, rating=-1)),  # an override says "not this"
        (["Continue"], Signals()),
    ],
)
def test_presses_at_a_proposal_compose_as_the_page_does(
    op: WebOperator, presses: list[str], expected: Signals
) -> None:
    asked = Asked(op, prompt(Moment.PROPOSAL, proposal=2, proposed_by="autonomy")).opened()
    for name in presses:
        assert op.press(name) is None
    assert asked.result() == expected


def test_one_press_of_bad_answers_and_the_next_press_meets_the_next_prompt(
    op: WebOperator,
) -> None:
    asked = Asked(op, prompt(Moment.PROPOSAL, proposal=2, proposed_by="autonomy")).opened()
    assert op.press("Bad") is None
    assert asked.result() == Signals(rating=-1)
    assert op.snapshot()["last_answer"] == "Bad"
    assert op.press("Override").startswith("no prompt is open")  # type: ignore[union-attr]


def test_a_button_that_is_off_is_refused_with_the_pages_hint_and_nothing_changes(
    op: WebOperator,
) -> None:
    asked = Asked(op, prompt(Moment.PROPOSAL, proposal=2, proposed_by="autonomy")).opened()
    before = op.snapshot()["version"]
    assert op.press("Left") == (
        "Left is off now: direct actions come right after an override, and at the start "
        "of each plan (after each unload)"
    )
    assert op.press("Jump") == (
        "unknown button 'Jump'; buttons: Override, Good, Bad, Left, Right, Forward, Back, Continue"
    )
    assert op.snapshot()["version"] == before
    assert op.press("Good") is None and asked.result() == Signals(rating=1)
    assert op.press("Good").startswith("no prompt is open")  # type: ignore[union-attr]


def test_directions_answer_a_direct_window_within_the_mask_and_not_overridden(
    op: WebOperator,
) -> None:
    asked = Asked(op, prompt(Moment.PLAN_START)).opened()
    assert op.press("Back") == "Back is off now: Back would leave the band at ring 0, sector 0"
    assert op.press("Good") == "Good is off now: rate the robot's action once it proposes one"
    assert op.press("Right") is None and asked.result() == Signals(direct_action=1)
    asked = Asked(op, prompt(Moment.AFTER_OVERRIDE, proposal=2, overridden=(2,))).opened()
    assert op.press("Forward").startswith("Forward is off now: Forward was just overridden")  # type: ignore[union-attr]
    assert op.press("Continue") is None and asked.result() == Signals()
