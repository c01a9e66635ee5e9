"""The Q-threshold copilot (Reddy, Dragan & Levine, "Shared autonomy via deep reinforcement
learning", RSS 2018).

Among the actions whose task value is within a fraction ``α`` of the best, the copilot takes the
one closest to the pilot's input: feasible are the ``a`` with
``Q(s, a) − min Q ≥ (1 − α) (max Q − min Q)`` (their offset by the smallest value, so that the
rule holds for negative values), and of those the one of least deviation from the human's action.
``α = 0`` leaves only optimal actions; ``α = 1`` lets every action through, so the human's.

Adapted to discrete task-level actions: ``Q`` is the planner's optimal action value of the task
(:class:`~.values.TaskValues`, R1 plus the optimal return after ``a``), in place of their learned
Q-network; the deviation is the paper's ``e`` of R2 (:func:`shared_autonomy.env.geometry.deviation`;
ties go to the higher ``Q``); with no human input at this step the copilot takes the autonomy's
choice, π0's most probable feasible action. The proposal ranks the chosen action first, then the
other feasible ones, then the rest, each group by π0 (floored, :func:`~.base.with_floor`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from shared_autonomy.arbitration.base import Arbitrated, Situation, with_floor
from shared_autonomy.arbitration.values import TaskValues
from shared_autonomy.env.geometry import deviation
from shared_autonomy.errors import ConfigError
from shared_autonomy.inference import InferenceConfig

_RANK_WEIGHTS = (0.85, 0.1, 0.04, 0.01)
"""Probabilities given to the actions by rank (chosen, feasible by π0, the rest by π0)."""


@dataclass(frozen=True)
class CopilotConfig:
    alpha: float = 0.2
    """The tolerance ``α`` (Reddy et al. treat it as the knob between the pilot's control and the
    copilot's; 0.2 is ours: close to optimal, with room for the person's preferred route)."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.alpha) and 0.0 <= self.alpha <= 1.0):
            raise ConfigError(f"arbitration 'copilot': alpha = {self.alpha} must be in [0, 1]")


class QThresholdCopilot:
    """The most human-like action among those within ``α`` of the best task value."""

    name = "copilot"
    inference: InferenceConfig | None = None

    def __init__(self, values: TaskValues, config: CopilotConfig | None = None) -> None:
        self.values = values
        self.config = config or CopilotConfig()

    def feasible(self, situation: Situation) -> list[int]:
        """The actions within ``α`` of the best task value at ``s``."""
        s = situation
        q = self.values.q(s.cell, s.carried, s.standing)
        mask = s.mask.tolist()
        allowed = [a for a in range(4) if mask[a] and math.isfinite(q[a])]
        low, high = min(q[a] for a in allowed), max(q[a] for a in allowed)
        bar = (1.0 - self.config.alpha) * (high - low)
        return [a for a in allowed if q[a] - low >= bar - 1e-12]

    def arbitrate(self, situation: Situation) -> Arbitrated:
        s = situation
        q = self.values.q(s.cell, s.carried, s.standing)
        feasible = self.feasible(s)
        prior = s.prior.tolist()
        if s.human_action is None:
            chosen = max(feasible, key=lambda a: prior[a])
        else:
            human = s.human_action
            chosen = min(feasible, key=lambda a: (deviation(a, human), -q[a]))
        rest = sorted(
            (a for a in range(4) if s.mask[a] and a != chosen),
            key=lambda a: (a not in feasible, -prior[a]),
        )
        probs = [0.0, 0.0, 0.0, 0.0]
        for weight, action in zip(_RANK_WEIGHTS, [chosen, *rest], strict=False):
            probs[action] = weight
        total = sum(probs)
        return Arbitrated(with_floor([p / total for p in probs], s), assisted=True)
