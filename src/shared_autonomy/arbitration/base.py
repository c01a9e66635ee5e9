"""The arbitration interface: what the per-step decision asks, and what it gets back.

At every protocol step the autonomy proposes the ``argmax`` of a distribution over the four
task-level actions (Algorithm 2). *Arbitration* is the rule that turns π0's prior, the mask, the
goal space and the human's inputs so far into that distribution. The paper's rule is policy
*adapting* (SHFT, Eqs. 1–3, :mod:`.adapting`); the baselines blend, optimise in hindsight or
constrain by task value (:mod:`.blend`, :mod:`.hindsight`, :mod:`.copilot`); ``none`` proposes π0
itself. Each implementation is a small class with a ``name`` and :meth:`Arbitration.arbitrate`.

>>> from shared_autonomy.env.layout import load_layout
>>> from shared_autonomy.inference import InferenceConfig, ShortHorizonStep
>>> layout = load_layout("paper")
>>> situation = Situation(
...     cell=(0, 0), carried=0, standing=layout.objects, goal_space=layout.objects,
...     mask=np.array([True, True, True, False]), prior=np.array([0.2, 0.7, 0.1, 0.0]),
...     human_action=None, shft=ShortHorizonStep(layout))
>>> make_arbitration("none", layout).arbitrate(situation).probs.tolist()
[0.2, 0.7, 0.1, 0.0]
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from shared_autonomy.env.layout import Cell, Layout
from shared_autonomy.errors import ConfigError
from shared_autonomy.inference import InferenceConfig, ShortHorizonStep

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

POSITIVE_FLOOR = 0.01
"""Share of π0 every baseline mixes into its distribution, ``(1 − ε) p + ε π0``, so that every
permissible action keeps a positive probability: the protocol's next-best fall-back ranks by it
and the long-horizon update divides by the probability an executed action had."""


@dataclass(frozen=True, eq=False)
class Situation:
    """What an arbitration sees at the state ``s`` of one protocol step."""

    cell: Cell
    carried: int
    """Objects in the hand."""
    standing: tuple[Cell, ...]
    """Cells of the objects still standing."""
    goal_space: tuple[Cell, ...]
    """``G``: the standing objects while the hand has room, else the storage."""
    mask: BoolArray
    """Permissible actions at ``s``."""
    prior: FloatArray
    """π0(· | s): the policy's probabilities (it has read the latest human action)."""
    human_action: int | None
    """The direct action the human gave at this step (a plan start), if any."""
    shft: ShortHorizonStep
    """The short-horizon step: the human's evidence ``g*`` and the goal belief
    ``p(g | history)``: Eq. 2 of the latest direct action, or of every one so far by recursive
    Bayes with ``InferenceConfig(accumulate=True)``."""

    def belief(self) -> dict[Cell, float]:
        """``p(g | history)`` over the current goal space: the SH step's belief restricted to
        ``G`` and renormalised; uniform over ``G`` before any evidence about it."""
        held = self.shft.belief
        weights = [held.get(g, 0.0) for g in self.goal_space]
        total = sum(weights)
        if total <= 0.0:
            return {g: 1.0 / len(self.goal_space) for g in self.goal_space}
        return {g: w / total for g, w in zip(self.goal_space, weights, strict=True)}


def most_probable(belief: dict[Cell, float]) -> Cell:
    """The goal of highest belief (the first of equals, in goal-space order)."""
    return max(belief, key=lambda g: belief[g])


@dataclass(frozen=True, eq=False)
class Arbitrated:
    """An arbitration's answer at ``s``."""

    probs: FloatArray
    """The distribution the proposal is the ``argmax`` of (its next-best ranking too)."""
    goal: Cell | None = None
    """The goal it inferred (recorded with the step), if any."""
    likelihood: FloatArray | None = None
    """``p(g* | a, s)`` when SHFT aligned the decision (recorded), else ``None``."""
    assisted: bool = False
    """True when the distribution is not π0's own (the step's source is then SHFT or
    ``assisted``)."""


class Arbitration(Protocol):
    """A rule that turns what the autonomy knows at ``s`` into the distribution it proposes by.

    ``inference``, when not ``None``, is the short-horizon step's settings the rule needs (the
    session builds its SH step with them instead of the study's)."""

    name: str
    inference: InferenceConfig | None

    def arbitrate(self, situation: Situation) -> Arbitrated: ...


@runtime_checkable
class Learns(Protocol):
    """An arbitration that learns from the person across a run's episodes (``route``: their
    route habit). What it has learned is part of the run's resume state
    (:class:`~shared_autonomy.store.checkpoint.RunState`), so a resumed run continues from it,
    and the session puts it back when it rolls a step back or an episode is replayed. The
    other rules keep nothing between calls."""

    def observe(self, situation: Situation) -> None:
        """Take in the direct action ``situation.human_action`` the person has just given at
        ``situation`` (the session calls it for every one: at a plan's start and after an
        override; the goal belief already holds its evidence)."""
        ...

    def learned(self) -> dict[str, float]:
        """What it has learned so far, as JSON-able numbers."""
        ...

    def restore(self, learned: Mapping[str, float]) -> None:
        """Go back to what :meth:`learned` returned."""
        ...


def learned_of(arbitration: Arbitration) -> dict[str, float]:
    """What ``arbitration`` has learned (``{}`` for a rule that learns nothing)."""
    return arbitration.learned() if isinstance(arbitration, Learns) else {}


def restore_learned(arbitration: Arbitration, learned: Mapping[str, float]) -> None:
    """Put back what :func:`learned_of` returned. ``{}`` (a fresh run's, or a state written
    before learning was kept) leaves the arbitration as it is."""
    if not learned:
        return
    if isinstance(arbitration, Learns):
        arbitration.restore(learned)
    else:
        raise ConfigError(
            f"arbitration {arbitration.name!r} learns nothing, but the state to restore holds "
            f"{sorted(learned)}: it was learned by another arbitration; resume the run with "
            "the method it began with"
        )


class NoArbitration:
    """π0 alone (EXP-1..4). The SH step is still consulted so that the inferred goal is
    recorded where the experiment collects direct actions (EXP-4 records ``g*``)."""

    name = "none"
    inference: InferenceConfig | None = None

    def arbitrate(self, situation: Situation) -> Arbitrated:
        s = situation
        aligned = s.shft.aligned(s.cell, s.goal_space, s.prior, s.mask)
        return Arbitrated(s.prior, None if aligned is None else aligned.goal)


def with_floor(probs: Sequence[float], situation: Situation) -> FloatArray:
    """``(1 − ε) p + ε π0`` over the permissible actions (:data:`POSITIVE_FLOOR`), normalised."""
    keep, eps = 1.0 - POSITIVE_FLOOR, POSITIVE_FLOOR
    prior, mask = situation.prior.tolist(), situation.mask.tolist()
    mixed = [keep * p + eps * q if m else 0.0 for p, q, m in zip(probs, prior, mask, strict=True)]
    total = sum(mixed)
    return np.array([m / total for m in mixed])


def one_hot(action: int) -> list[float]:
    probs = [0.0, 0.0, 0.0, 0.0]
    probs[action] = 1.0
    return probs


def make_arbitration(name: str, layout: Layout, **settings: object) -> Arbitration:
    """The arbitration called ``name`` (see :data:`ARBITRATIONS`) for ``layout``."""
    from shared_autonomy.arbitration.registry import make

    return make(name, layout, **settings)
