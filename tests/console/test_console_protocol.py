"""The socket message schema, the buttons' gating per experiment (Table 2), the rate limit."""

from __future__ import annotations

import json

import pytest

from shared_autonomy.channels import EXPERIMENTS, Allowed, Moment, Prompt, WorldView
from shared_autonomy.console import BUTTONS, TokenBucket, button_states, parse_message
from shared_autonomy.console.protocol import (
    MAX_MESSAGE_BYTES,
    HelloMessage,
    QuestionnaireMessage,
    SignalsMessage,
)

WORLD = WorldView(
    cell=(0, 3),
    carried=0,
    capacity=1,
    standing=((2, 2),),
    storage=(0, 3),
    goal_space=((2, 2),),
    mask=(False, True, True, False),  # at the band's left edge and inner ring: no L, no B
)


def test_valid_messages_parse_to_their_models() -> None:
    assert parse_message(json.dumps({"type": "hello", "client": "abcdef0123"})) == HelloMessage(
        type="hello", client="abcdef0123"
    )
    signals = parse_message('{"type": "signals", "prompt": 4, "override": true, "rating": -1}')
    assert signals == SignalsMessage(
        type="signals", prompt=4, override=True, rating=-1, direct_action=None
    )
    q = parse_message('{"type": "questionnaire", "run": 2, "scores": [1, 2, 3, 4, 7]}')
    assert isinstance(q, QuestionnaireMessage) and q.scores == [1, 2, 3, 4, 7]


@pytest.mark.parametrize(
    ("raw", "reason"),
    [
        ("{not json", "message is not JSON"),
        ("[1, 2]", "message must be a JSON object with a 'type', not list"),
        ('{"type": "dance"}', "unknown message type 'dance'; expected one of: hello, signals"),
        ('{"prompt": 1}', "unknown message type None"),
        (
            '{"type": "signals", "prompt": 1, "direct_action": 4}',
            "field 'direct_action' = 4: must be at most 3 (direct actions are L=0, R=1, F=2, B=3)",
        ),
        (
            '{"type": "signals", "prompt": 1, "direct_action": -1}',
            "field 'direct_action' = -1: must be at least 0",
        ),
        (
            '{"type": "signals", "prompt": 1, "direct_action": "2"}',
            "field 'direct_action' = \"2\": must be a valid integer",
        ),
        (
            '{"type": "signals", "prompt": 1, "rating": 2}',
            "field 'rating' = 2: must be the integer -1, 0 or 1 (Bad = -1, none = 0, Good = +1)",
        ),
        (
            '{"type": "signals", "prompt": 1, "rating": true}',
            "field 'rating' = true: must be the integer -1, 0 or 1 (Bad = -1, none = 0, Good",
        ),
        (
            '{"type": "signals", "prompt": 1, "rating": 1.0}',
            "field 'rating' = 1.0: must be the integer -1, 0 or 1",
        ),
        (
            '{"type": "signals", "prompt": 1, "override": true, "rating": 1}',
            "an override rated +1 contradicts itself",
        ),
        (
            '{"type": "signals", "prompt": 1, "override": 1}',
            "field 'override' = 1: must be a valid boolean",
        ),
        ('{"type": "signals"}', "field 'prompt' is missing from the 'signals' message"),
        (
            '{"type": "signals", "prompt": 1, "robot": "go"}',
            "field 'robot' is not part of a 'signals' message: remove it",
        ),
        ('{"type": "hello", "client": "x"}', "field 'client' = \"x\": String should match"),
        (
            '{"type": "questionnaire", "run": 1, "scores": [1, 2, 3, 4, 8]}',
            "field 'scores' = [1, 2, 3, 4, 8]: must be at most 7",
        ),
        (
            '{"type": "questionnaire", "run": 1, "scores": [4, 4]}',
            "field 'scores' = [4, 4]: List should have at least 5 items",
        ),
    ],
)
def test_bad_messages_are_refused_with_a_reason(raw: str, reason: str) -> None:
    result = parse_message(raw)
    assert isinstance(result, str)
    assert result.startswith(reason), result


def test_an_oversized_message_is_not_even_parsed() -> None:
    result = parse_message("x" * (MAX_MESSAGE_BYTES + 1))
    size = MAX_MESSAGE_BYTES
    assert result == f"message of {size + 1} bytes is longer than {size}: not read"
    wide = "界" * (size // 3 + 1)  # fewer characters than the cap, more bytes
    assert len(wide) < size
    expected = f"message of {3 * len(wide)} bytes is longer than {size}: not read"
    assert parse_message(wide) == expected


def enabled(states: dict[str, object]) -> set[str]:
    return {name for name, state in states.items() if state.enabled}  # type: ignore[attr-defined]


def test_proposal_buttons_per_experiment_follow_table_2() -> None:
    proposal = Prompt(
        Moment.PROPOSAL,
        Allowed(rating=True, override=True),
        WORLD,
        "EXP-1",
        0,
        0,
        proposal=2,
        proposed_by="autonomy",
    )
    hints = {}
    for name, experiment in EXPERIMENTS.items():
        states = button_states(proposal, experiment, "")
        assert list(states) == list(BUTTONS)
        # Feedback is collected in every experiment (§6.3); direct actions never at a proposal.
        assert enabled(states) == {"Override", "Good", "Bad", "Continue"}, name
        hints[name] = states["Left"].hint
    assert hints["EXP-1"] == (
        "no direct actions in this part: rate the robot's action, or override it"
    )
    assert hints["EXP-2"] == hints["EXP-1"]  # the hint never names the experiment
    assert hints["EXP-3"] == "direct actions come only right after an override"
    assert hints["EXP-4"] == hints["EXP-5"]
    assert "at the start of each plan" in hints["EXP-5"]


def test_the_last_action_left_cannot_be_overridden_and_the_page_says_why() -> None:
    last = Prompt(
        Moment.PROPOSAL,
        Allowed(rating=True, override=False, hint="this is the last permissible action"),
        WORLD,
        "EXP-3",
        0,
        3,
        proposal=1,
        overridden=(2,),
    )
    states = button_states(last, EXPERIMENTS["EXP-3"], "")
    assert enabled(states) == {"Good", "Bad", "Continue"}
    assert states["Override"].hint == "this is the last permissible action"


@pytest.mark.parametrize("moment", [Moment.PLAN_START, Moment.AFTER_OVERRIDE])
def test_direction_windows_open_only_permissible_directions(moment: Moment) -> None:
    prompt = Prompt(moment, Allowed(direct=True), WORLD, "EXP-5", 0, 0, proposal=None)
    states = button_states(prompt, EXPERIMENTS["EXP-5"], "")
    assert enabled(states) == {"Right", "Forward", "Continue"}
    assert states["Left"].hint == "Left would leave the band at ring 0, sector 3"
    assert states["Back"].hint == "Back would leave the band at ring 0, sector 3"
    assert "rate the robot's action" in states["Good"].hint
    assert states["Override"].hint.startswith(
        "nothing to override" if moment is Moment.PLAN_START else "already overridden"
    )


def test_the_direction_just_overridden_is_off_with_the_reason() -> None:
    prompt = Prompt(
        Moment.AFTER_OVERRIDE, Allowed(direct=True), WORLD, "EXP-3", 0, 0, proposal=1,
        overridden=(1,),
    )  # fmt: skip
    states = button_states(prompt, EXPERIMENTS["EXP-3"], "")
    assert enabled(states) == {"Forward", "Continue"}
    assert states["Right"].hint.startswith("Right was just overridden here")


def test_without_a_prompt_every_button_is_off_with_the_console_message() -> None:
    states = button_states(None, EXPERIMENTS["EXP-5"], "the robot is learning")
    assert enabled(states) == set()
    assert {s.hint for s in states.values()} == {"the robot is learning"}


def test_token_bucket_refills_at_its_rate() -> None:
    now = [0.0]
    bucket = TokenBucket(rate=10.0, burst=3, clock=lambda: now[0])
    assert [bucket.take() for _ in range(4)] == [True, True, True, False]
    now[0] = 0.1  # one token back after 1/rate seconds
    assert [bucket.take(), bucket.take()] == [True, False]
    now[0] = 10.0  # never more than the burst
    assert sum(bucket.take() for _ in range(10)) == 3
