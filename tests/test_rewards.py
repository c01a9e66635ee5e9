"""Reward terms of Eq. 4, by hand."""

from __future__ import annotations

import pytest

from shared_autonomy.channels import EXPERIMENTS
from shared_autonomy.env import Action
from shared_autonomy.rewards import (
    RewardTerms,
    deviation,
    deviation_term,
    live_terms,
    override_term,
    rating_term,
    total_reward,
)


@pytest.mark.parametrize(
    ("a", "h", "e"),
    [
        (Action.L, Action.L, 0.0),
        (Action.L, Action.R, 1.0),
        (Action.F, Action.B, 1.0),
        (Action.L, Action.F, 0.5),
        (Action.B, Action.R, 0.5),
    ],
)
def test_deviation(a: Action, h: Action, e: float) -> None:
    assert deviation(a, h) == e == deviation(h, a)


def test_terms() -> None:
    assert deviation_term(Action.L, None) == 0.0
    assert deviation_term(Action.L, Action.R) == -1.0
    assert rating_term(-1) == -1.0 and rating_term(0) == 0.0
    assert override_term(True) == -1.0 and override_term(False) == 0.0


def test_weighted_sum_per_experiment() -> None:
    terms = RewardTerms(r1=0.2, r2=-1.0, r3=-1.0, r4=-1.0)
    assert total_reward(terms, EXPERIMENTS["EXP-1"]) == pytest.approx(0.2 - 16)
    assert total_reward(terms, EXPERIMENTS["EXP-2"]) == pytest.approx(0.2 - 8 - 16)
    assert total_reward(terms, EXPERIMENTS["EXP-3"]) == pytest.approx(0.2 - 4 - 8 - 16)
    assert live_terms(terms, EXPERIMENTS["EXP-1"]) == RewardTerms(0.2, 0.0, 0.0, -1.0)
    # An override always lowers R, whatever else happened.
    for exp in EXPERIMENTS.values():
        with_override = total_reward(RewardTerms(0.1, 0.0, 1.0, -1.0), exp)
        without = total_reward(RewardTerms(0.1, 0.0, 1.0, 0.0), exp)
        assert with_override < without
