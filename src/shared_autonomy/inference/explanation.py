"""The record of what short-horizon fine-tuning did at one state (the paper's Figure 9).

>>> step = Explanation(cell=(0, 0), human_action=0, goals=((1, 1),), goal_probs=(1.0,),
...                    goal=(1, 1), likelihoods=(0.5, 0.0, 0.5, 0.0),
...                    prior=(0.25, 0.25, 0.25, 0.25), posterior=(0.5, 0.0, 0.5, 0.0), action=0)
>>> step.as_dict()["goal"], step.degenerate
([1, 1], False)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from shared_autonomy.env.layout import Cell


@dataclass(frozen=True)
class Explanation:
    """What short-horizon fine-tuning did at one state: the numbers of the paper's Figure 9.

    Probabilities over actions are in code order L, R, F, B.
    """

    cell: Cell
    """The state's cell ``s``."""
    human_action: int
    """The direct human action ``aH`` that gave the evidence."""
    goals: tuple[Cell, ...]
    """The goal space ``G``, in the order the probabilities follow."""
    goal_probs: tuple[float, ...]
    """``p(g | aH, s)`` (Eq. 2), or ``p(g | history)`` with accumulated evidence."""
    goal: Cell
    """The evidence ``g*``."""
    likelihoods: tuple[float, ...]
    """``p(g* | a, s)`` (Eq. 3), or the goal-marginal likelihood in ``marginal`` mode."""
    prior: tuple[float, ...]
    """The base policy π0(a | s)."""
    posterior: tuple[float, ...]
    """The aligned policy π_sh(a | g*, s) (Eq. 1)."""
    action: int
    """``argmax`` of the posterior (first maximum)."""
    degenerate: bool = False
    """True when no permissible action had posterior mass and the likelihood was returned."""

    def as_dict(self) -> dict[str, Any]:
        """Plain lists and ints (the ``explain --json`` object)."""
        return {
            "goal": list(self.goal),
            "goal_probs": list(self.goal_probs),
            "likelihoods": list(self.likelihoods),
            "prior": list(self.prior),
            "posterior": list(self.posterior),
            "action": self.action,
            "cell": list(self.cell),
            "human_action": self.human_action,
            "goals": [list(g) for g in self.goals],
            "degenerate": self.degenerate,
        }
