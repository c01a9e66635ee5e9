"""Channels: button encoding, refusals, and Table 2 as configs."""

from __future__ import annotations

import pytest

from shared_autonomy.channels import (
    EXPERIMENTS,
    Allowed,
    ExperimentConfig,
    Signals,
    check_signals,
    from_buttons,
    get_experiment,
)
from shared_autonomy.errors import ConfigError

# Table 2 of the paper: R1 R2 R3 R4(w/o aH) R4(w/ aH) aH-after-unload SHFT LHFT
TABLE_2 = {
    "EXP-1": (True, False, False, True, False, False, False, True),
    "EXP-2": (True, False, True, True, False, False, False, True),
    "EXP-3": (True, True, True, False, True, False, False, True),
    "EXP-4": (True, True, True, False, True, True, False, True),
    "EXP-5": (True, True, True, False, True, True, True, True),
}


@pytest.mark.parametrize("name", list(TABLE_2))
def test_experiments_are_table_2(name: str) -> None:
    exp = EXPERIMENTS[name]
    r4_without = exp.r4 and not exp.direct_after_override
    r4_with = exp.r4 and exp.direct_after_override
    row = (exp.r1, exp.r2, exp.r3, r4_without, r4_with, exp.direct_after_unload, exp.shft, exp.lhft)
    assert row == TABLE_2[name]
    assert exp.weights == (1.0, 4.0, 8.0, 16.0)


def test_buttons_encode_to_signals() -> None:
    assert from_buttons(good=True).signals == Signals(rating=1)
    assert from_buttons(bad=True, override=True).signals == Signals(override=True, rating=-1)
    assert from_buttons(direct=3).signals == Signals(direct_action=3)
    assert from_buttons().signals is not None and from_buttons().signals.empty
    refused = from_buttons(good=True, bad=True)
    assert refused.signals is None and "both rating buttons" in (refused.reason or "")
    assert "not an action code 0..3" in (from_buttons(direct=4).reason or "")
    for cut in (-0.5, 3.9, True):  # a float cut to an index (-0.5 gave L), or a bool
        reading = from_buttons(direct=cut)  # type: ignore[arg-type]
        assert reading.signals is None and "not an action code" in (reading.reason or "")


@pytest.mark.parametrize(
    ("signals", "allowed", "reason"),
    [
        (
            Signals(direct_action=1),
            Allowed(rating=True, override=True),
            "direct action is not allowed",
        ),
        (Signals(direct_action=9), Allowed(direct=True), "outside 0..3"),
        (Signals(direct_action=True), Allowed(direct=True), "direct action True is outside"),  # type: ignore[arg-type]
        (Signals(override=True), Allowed(direct=True), "override is not allowed"),
        (Signals(rating=1), Allowed(direct=True), "a rating is not allowed"),
        (Signals(rating=2), Allowed(rating=True), "must be the integer -1, 0 or +1"),
        (Signals(rating=True), Allowed(rating=True), "rating True must be the integer"),  # type: ignore[arg-type]
        (Signals(rating=1.0), Allowed(rating=True), "rating 1.0 must be the integer"),  # type: ignore[arg-type]
    ],
)
def test_refusals_name_the_reason(signals: Signals, allowed: Allowed, reason: str) -> None:
    message = check_signals(signals, allowed)
    assert message is not None and reason in message


def test_allowed_signals_pass() -> None:
    assert check_signals(Signals(override=True, rating=-1), Allowed(True, True)) is None
    assert check_signals(Signals(direct_action=0), Allowed(direct=True)) is None
    assert check_signals(Signals(), Allowed()) is None


def test_get_experiment_accepts_spellings_and_refuses_unknown() -> None:
    assert get_experiment("exp3") is EXPERIMENTS["EXP-3"]
    assert get_experiment(5) is EXPERIMENTS["EXP-5"]
    with pytest.raises(ConfigError, match="experiment 'EXP-9' is unknown"):
        get_experiment("EXP-9")
    with pytest.raises(ConfigError, match="field 'weights'"):
        ExperimentConfig("X", weights=(1.0, 2.0))  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"c1\.\.c4 >= 0 \(each term has its sign"):
        ExperimentConfig("X", weights=(1.0, 4.0, 8.0, -16.0))  # an override would raise R
