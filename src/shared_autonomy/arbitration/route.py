"""Route-aware hindsight: hindsight optimisation's goal belief, and the person's own route habit.

(The project's own method, not a published one.) Two things a person at the controller shows
the autonomy are used: *where* they are heading (the Boltzmann goal belief of their direct
actions, as hindsight optimisation reads it) and *how* they like to get there — whether their
direct actions slew along the ring first or reach in or out first, counted over every direct
action where both would have approached the goal they were heading for, across the run's
episodes (a Beta(1, 1) estimate). The proposal is the action most likely to be the person's
own next step: the one that approaches the most goals by belief, ``Σ_g p(g | history)`` over the
goals it approaches without grabbing another object on the way, ties broken toward the person's
preferred axis; where no action approaches any likely goal, hindsight optimisation's ranking.

It rests on the same two assumptions the simulated participants are built on (a goal, a route
habit; :mod:`shared_autonomy.operators.simulated`), so its advantage on simulated people is in
part by construction; on real people it is a hypothesis to test.
"""

from __future__ import annotations

from collections.abc import Mapping

from shared_autonomy.arbitration.base import (
    Arbitrated,
    Situation,
    most_probable,
    one_hot,
    with_floor,
)
from shared_autonomy.arbitration.hindsight import HindsightOptimisation
from shared_autonomy.arbitration.values import GoalValues
from shared_autonomy.env.geometry import manhattan, next_cell
from shared_autonomy.errors import ConfigError
from shared_autonomy.inference import InferenceConfig

_SLEWS = (True, True, False, False)
"""Whether each action L, R, F, B slews along the ring (else it reaches in or out)."""


def _count(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and value >= 1.0


class RouteAware:
    """Hindsight's goal belief, and the person's route habit learned from their direct actions."""

    name = "route"
    inference: InferenceConfig | None = None

    def __init__(self, values: GoalValues) -> None:
        self.hindsight = HindsightOptimisation(values)
        self.slews = 1.0
        self.reaches = 1.0

    def learned(self) -> dict[str, float]:
        """The route habit's Beta counts (see :class:`~shared_autonomy.arbitration.base.Learns`).

        >>> from shared_autonomy.arbitration import make_arbitration
        >>> from shared_autonomy.env.layout import load_layout
        >>> route = make_arbitration("route", load_layout("paper"))
        >>> route.learned()
        {'slews': 1.0, 'reaches': 1.0}
        >>> route.restore({"slews": 3.0, "reaches": 1.0}); route.slews
        3.0
        """
        return {"slews": self.slews, "reaches": self.reaches}

    def restore(self, learned: Mapping[str, float]) -> None:
        """Go back to the counts :meth:`learned` returned."""
        slews, reaches = learned.get("slews"), learned.get("reaches")
        if len(learned) != 2 or not (_count(slews) and _count(reaches)):
            raise ConfigError(
                f"route's learned state {dict(learned)!r} must be the counts "
                "{'slews': n, 'reaches': m}, each a number >= 1 (a Beta(1, 1) start plus "
                "what was counted)"
            )
        self.slews, self.reaches = float(slews), float(reaches)  # type: ignore[arg-type]

    def _toward(self, s: Situation, goal: tuple[int, int]) -> list[int]:
        here = manhattan(s.cell, goal)
        return [a for a in range(4) if s.mask[a] and manhattan(next_cell(s.cell, a), goal) < here]

    def _learn(self, s: Situation, goal: tuple[int, int]) -> None:
        toward = self._toward(s, goal)
        axes = {_SLEWS[a] for a in toward}
        if s.human_action in toward and axes == {True, False}:
            if _SLEWS[s.human_action]:
                self.slews += 1.0
            else:
                self.reaches += 1.0

    def observe(self, situation: Situation) -> None:
        """Count the person's direct action where both route styles approach the goal they
        are most probably heading for."""
        if situation.human_action is not None:
            self._learn(situation, most_probable(situation.belief()))

    def arbitrate(self, situation: Situation) -> Arbitrated:
        """See the module docstring."""
        s = situation
        belief = s.belief()
        goal = most_probable(belief)
        score = [0.0, 0.0, 0.0, 0.0]
        for g, p in belief.items():
            for a in self._toward(s, g):
                there = next_cell(s.cell, a)
                if there == g or there not in s.standing:
                    score[a] += p
        best = max(score)
        clean = [a for a in range(4) if best > 0.0 and score[a] >= best - 1e-12]
        base = self.hindsight.ranking(s, belief)
        if not clean:
            return Arbitrated(with_floor(base, s), goal=goal, assisted=True)
        slew_first = self.slews >= self.reaches
        chosen = min(clean, key=lambda a: (_SLEWS[a]) != slew_first)
        probs = [0.85 * h + 0.15 * b for h, b in zip(one_hot(chosen), base, strict=True)]
        return Arbitrated(with_floor(probs, s), goal=goal, assisted=True)
