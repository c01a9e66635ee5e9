"""Shared encoder layer L2 (Block IX): channel signals turned into the reward terms of Eq. 4.

``R = c1 R1 + c2 R2 + c3 R3 + c4 R4 = cᵀR`` (paper Eq. 4), with

- ``R1`` the task reward from the world (:class:`~shared_autonomy.env.TaskReward`);
- ``R2 = −|e|``, ``e`` the normalised deviation of the autonomous action from the human's
  direct action: 0 for the same action, 1 for the opposite one and
  :data:`PERPENDICULAR_DEVIATION` = 0.5 for a perpendicular one (a quarter turn is half of a
  reversal); 0 when the human gave no direct action;
- ``R3 ∈ {−1, 0, +1}`` the operator's rating of the step (the paper's satisfaction buttons);
- ``R4 = −1`` on an override, else 0: the paper's Algorithm 2 sets an override flag and calls
  the term "negative reward related to human overriding", so it enters with a positive
  weight ``c4`` and a negative value, and always lowers ``R``.

Each experiment switches terms on or off (Table 2); the four terms are always kept
separately so that any other weighting can be recomputed from the stored steps.

>>> deviation(0, 0), deviation(0, 1), deviation(0, 2)
(0.0, 1.0, 0.5)
>>> from shared_autonomy.channels import EXPERIMENTS
>>> terms = RewardTerms(r1=-0.03, r2=-0.5, r3=1.0, r4=-1.0)
>>> round(total_reward(terms, EXPERIMENTS["EXP-1"]), 2)    # only R1 and R4 are live
-16.03
>>> round(total_reward(terms, EXPERIMENTS["EXP-5"]), 2)    # -0.03 - 2 + 8 - 16
-10.03
"""

from __future__ import annotations

from dataclasses import dataclass

from shared_autonomy.channels import ExperimentConfig
from shared_autonomy.env.geometry import PERPENDICULAR_DEVIATION, deviation


def deviation_term(autonomous: int, human: int | None) -> float:
    """``R2``: ``−|e|`` against the human's direct action, 0 without one."""
    return 0.0 if human is None else -abs(deviation(autonomous, human))


def rating_term(rating: int) -> float:
    """``R3``: the operator's rating, +1, −1 or 0."""
    return float(rating)


def override_term(overridden: bool) -> float:
    """``R4``: −1 on an override."""
    return -1.0 if overridden else 0.0


@dataclass(frozen=True)
class RewardTerms:
    """The four terms of one step, before weighting."""

    r1: float = 0.0
    r2: float = 0.0
    r3: float = 0.0
    r4: float = 0.0

    def as_tuple(self) -> tuple[float, float, float, float]:
        return (self.r1, self.r2, self.r3, self.r4)


def live_terms(terms: RewardTerms, experiment: ExperimentConfig) -> RewardTerms:
    """The terms with those the experiment does not use set to 0."""
    on1, on2, on3, on4 = experiment.live_terms
    return RewardTerms(
        terms.r1 if on1 else 0.0,
        terms.r2 if on2 else 0.0,
        terms.r3 if on3 else 0.0,
        terms.r4 if on4 else 0.0,
    )


def total_reward(terms: RewardTerms, experiment: ExperimentConfig) -> float:
    """``R = cᵀR`` over the experiment's live terms."""
    c1, c2, c3, c4 = experiment.weights
    on1, on2, on3, on4 = experiment.live_terms
    weighted = (
        c1 * (terms.r1 if on1 else 0.0),
        c2 * (terms.r2 if on2 else 0.0),
        c3 * (terms.r3 if on3 else 0.0),
        c4 * (terms.r4 if on4 else 0.0),
    )
    return float(sum(weighted))


def reward_terms(
    experiment: ExperimentConfig,
    r1: float,
    action: int,
    human: int | None,
    rating: int,
    override: bool,
) -> RewardTerms:
    """The live terms of one step: task reward ``r1``, the deviation of ``action`` from the
    human's direct action, the rating and the override, with the experiment's off terms 0."""
    on1, on2, on3, on4 = experiment.live_terms
    return RewardTerms(
        r1=r1 if on1 else 0.0,
        r2=deviation_term(action, human) if on2 else 0.0,
        r3=rating_term(rating) if on3 else 0.0,
        r4=override_term(override) if on4 else 0.0,
    )


__all__ = [
    "PERPENDICULAR_DEVIATION",
    "RewardTerms",
    "deviation",
    "deviation_term",
    "override_term",
    "rating_term",
    "reward_terms",
    "total_reward",
]
