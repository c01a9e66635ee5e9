"""Hindsight optimisation (Javdani, Srinivasa & Bagnell, "Shared autonomy via hindsight
optimization", RSS 2015; Javdani et al., IJRR 2018).

Shared autonomy as a POMDP over the user's goal, approximated by assuming the goal is revealed
after the next step: the assistance takes ``argmin_a Σ_g p(g | history) Q_g(s, a)`` in cost terms,
i.e. the action of best expected value under the goal posterior.

Adapted to discrete task-level actions: ``Q_g`` is the planner's value of moving with ``a`` and
then going straight to ``g`` (minus option times, :class:`~.values.GoalValues`); the posterior is
the Boltzmann goal inference (Eq. 2, :mod:`shared_autonomy.inference`) of the latest direct
action — of every one so far, by recursive Bayes, with ``[inference] accumulate = true`` —
uniform over the goal space before any. The proposal ranks actions by expected value through a
softmax of temperature ``temperature`` (seconds) — its ``argmax`` is hindsight optimisation's
action — floored by π0 (:func:`~.base.with_floor`) so that every action keeps a probability.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from shared_autonomy.arbitration.base import Arbitrated, Situation, most_probable, with_floor
from shared_autonomy.arbitration.values import GoalValues
from shared_autonomy.env.layout import Cell
from shared_autonomy.errors import ConfigError
from shared_autonomy.inference import InferenceConfig


@dataclass(frozen=True)
class HindsightConfig:
    temperature: float = 0.1
    """Softmax temperature over expected values, s (only the ranking below the best action
    depends on it; ours)."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.temperature) and self.temperature > 0):
            raise ConfigError(
                f"arbitration 'hindsight': temperature = {self.temperature} must be positive"
            )


class HindsightOptimisation:
    """``argmax_a Σ_g p(g | history) Q_g(s, a)``."""

    name = "hindsight"
    inference: InferenceConfig | None = None

    def __init__(self, values: GoalValues, config: HindsightConfig | None = None) -> None:
        self.values = values
        self.config = config or HindsightConfig()

    def arbitrate(self, situation: Situation) -> Arbitrated:
        s = situation
        belief = s.belief()
        return Arbitrated(
            with_floor(self.ranking(s, belief), s), goal=most_probable(belief), assisted=True
        )

    def ranking(self, situation: Situation, belief: dict[Cell, float]) -> list[float]:
        """The softmax of ``Σ_g p(g) Q_g(s, ·)`` over the permissible actions."""
        s = situation
        expected = [0.0, 0.0, 0.0, 0.0]
        for goal, p in belief.items():
            if p > 0.0:
                q = self.values.q(s.cell, goal)
                expected = [e + p * v for e, v in zip(expected, q, strict=True)]
        mask = s.mask.tolist()
        best = max(e for e, m in zip(expected, mask, strict=True) if m)
        t = self.config.temperature
        scores = [
            math.exp((e - best) / t) if m else 0.0 for e, m in zip(expected, mask, strict=True)
        ]
        total = sum(scores)
        return [x / total for x in scores]
