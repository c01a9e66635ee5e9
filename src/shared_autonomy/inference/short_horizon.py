"""The short-horizon step of paper §3.3 as a small state machine (:class:`ShortHorizonStep`).

It opens at a direct human action, holds ``g*`` and recomputes the aligned posterior at each
new state (through the one-state path), and closes at the next direct action, when ``g*`` is
reached, or when ``g*`` leaves the goal space.
"""

from __future__ import annotations

from collections.abc import Sequence
from enum import StrEnum
from typing import NamedTuple

from numpy.typing import ArrayLike

from shared_autonomy.env.layout import Cell, Layout
from shared_autonomy.env.world import WorldTables
from shared_autonomy.inference.batched import infer_goal, update_goal_belief
from shared_autonomy.inference.checks import (
    cell_tuple,
    goal_tuple,
    human_next,
    layout_of,
    mask_list,
    prior_list,
)
from shared_autonomy.inference.config import DEFAULT_CONFIG, InferenceConfig
from shared_autonomy.inference.explanation import Explanation
from shared_autonomy.inference.one_state import (
    Evidence,
    align_one,
    explain_one,
    goal_probs_one,
    table_for,
)

_NOTHING_HELD = Evidence((), [], 0)


class StepAlignment(NamedTuple):
    """What :meth:`ShortHorizonStep.aligned` returns (probabilities in order L, R, F, B)."""

    goal: Cell
    """The evidence ``g*``."""
    likelihoods: list[float]
    """``p(g* | a, s)`` (Eq. 3), or the goal-marginal likelihood in ``marginal`` mode."""
    posterior: list[float]
    """The aligned policy π_sh(a | g*, s) (Eq. 1)."""


class CloseReason(StrEnum):
    """Why a short-horizon step ended (paper §3.3)."""

    DIRECT_ACTION = "direct_action"
    """The human gave the next direct action (which opens the next SH step)."""
    GOAL_REACHED = "goal_reached"
    """The end-effector arrived at ``g*``."""
    GOAL_LEFT = "goal_left_space"
    """``g*`` is no longer in the goal space (grabbed, or the plan changed)."""
    CLOSED = "closed"
    """Closed explicitly (:meth:`ShortHorizonStep.close`, :meth:`ShortHorizonStep.reset`)."""


class ShortHorizonStep:
    """The short-horizon step of §3.3 as a small state machine.

    It opens at a direct human action (:meth:`open`, which infers and holds ``g*``),
    recomputes the aligned posterior at every new state (:meth:`posterior_at`), and closes
    at the next direct action, when ``g*`` is reached, or when ``g*`` leaves the goal space;
    while closed, :meth:`posterior_at` returns ``None`` and the caller acts on π0. With
    ``config.accumulate`` the goal belief survives from one SH step to the next (recursive
    Bayes with ``config.hazard``); :meth:`reset` forgets it (a new episode).

    Driven from a :class:`~shared_autonomy.env.FellerBuncherEnv`:

    >>> from shared_autonomy.env import Action, FellerBuncherEnv
    >>> env = FellerBuncherEnv()
    >>> _ = env.reset(seed=0)
    >>> sh = ShortHorizonStep(env.layout)
    >>> sh.open(env.cell, Action.L, env.goal_space)        # the §7.1 situation
    (1, 1)
    >>> prior = [0.142, 0.673, 0.087, 0.098]
    >>> step = sh.posterior_at(env.cell, env.goal_space, prior, env.action_masks())
    >>> step.action
    0
    >>> _ = env.step(step.action)                           # to [0, 1]; g* is one F away
    >>> sh.posterior_at(env.cell, env.goal_space, prior, env.action_masks()).action
    2
    >>> _ = env.step(Action.F)                              # grabs the tree at g* = [1, 1]
    >>> sh.posterior_at(env.cell, env.goal_space, prior, env.action_masks()) is None
    True
    >>> sh.close_reason
    <CloseReason.GOAL_REACHED: 'goal_reached'>
    """

    def __init__(self, band: Layout | WorldTables, config: InferenceConfig | None = None):
        self.layout = layout_of(band)
        self.config = config or DEFAULT_CONFIG
        self._table = table_for(self.layout, self.config.beta)
        self._goal: Cell | None = None
        self._human_action = -1
        self._goals: tuple[Cell, ...] = ()
        self._belief: dict[Cell, float] = {}
        self._space_seen: tuple[Cell, ...] | None = None
        self._held = _NOTHING_HELD
        self.opened_at: Cell | None = None
        """The cell where the open SH step began (``None`` while closed)."""
        self.close_reason: CloseReason | None = None
        """Why the last SH step ended (``None`` before the first one ended)."""

    @property
    def is_open(self) -> bool:
        """True between a direct human action and the end of its SH step."""
        return self._goal is not None

    @property
    def goal(self) -> Cell | None:
        """The held evidence ``g*``, or ``None`` while closed."""
        return self._goal

    @property
    def belief(self) -> dict[Cell, float]:
        """``p(g | history)`` over the goals of the last direct action."""
        return dict(self._belief)

    def open(
        self,
        cell: Cell | Sequence[int],
        human_action: int | str,
        goal_space: Sequence[Cell] | Sequence[Sequence[int]],
    ) -> Cell:
        """Start an SH step at a direct human action (closing an open one); return ``g*``.

        Raises:
            LayoutError: ``cell`` or a goal is outside the band.
            InvalidActionError: ``human_action`` leaves the band.
            ConfigError: the goal space is empty or lists a cell twice.
        """
        here = cell_tuple(self.layout, cell, "cell")
        code, reached = human_next(self.layout, here, human_action)
        goals = goal_tuple(self.layout, goal_space)
        evidence, best = goal_probs_one(reached, goals, self._table)
        if self.config.accumulate and self._belief:
            history = [self._belief.get(g, 0.0) for g in goals]
            weights = update_goal_belief(history, evidence, self.config.hazard).tolist()
            best = int(infer_goal(weights))
        else:
            weights = evidence
        if self.is_open:
            self.close(CloseReason.DIRECT_ACTION)
        self._goal = goals[best]
        self._goals = goals
        self._human_action = code
        self._belief = dict(zip(goals, weights, strict=True))
        self._forget_space()
        self.opened_at = here
        return self._goal

    def posterior_at(
        self,
        cell: Cell | Sequence[int],
        goal_space: Sequence[Cell] | Sequence[Sequence[int]],
        prior: ArrayLike,
        mask: ArrayLike | None = None,
    ) -> Explanation | None:
        """The aligned posterior at the current state, or ``None`` if the SH step is closed.

        Closes the step first (and returns ``None``) when ``cell`` is ``g*`` or ``g*`` is
        not in ``goal_space``. ``mask`` (e.g. ``env.action_masks()``) is ANDed with the
        band's permissibility.
        """
        held = self._held_at(cell, goal_space)
        if held is None:
            return None
        here, evidence = held
        return explain_one(
            self.layout,
            here,
            self._human_action,
            evidence,
            prior_list(prior),
            self.config,
            self._table,
            mask_list(mask),
        )

    def aligned(
        self,
        cell: Cell | Sequence[int],
        goal_space: Sequence[Cell] | Sequence[Sequence[int]],
        prior: ArrayLike,
        mask: ArrayLike | None = None,
    ) -> StepAlignment | None:
        """:meth:`posterior_at` without the full record: ``g*``, the likelihoods and the
        posterior (the protocol's per-step path). Same numbers, same closing rules.

        >>> from shared_autonomy.env import Action, load_layout
        >>> sh = ShortHorizonStep(load_layout("paper"))
        >>> _ = sh.open((0, 0), Action.L, [(1, 1), (3, 2)])
        >>> step = sh.aligned((0, 1), [(1, 1), (3, 2)], [0.25, 0.25, 0.25, 0.25])
        >>> step.goal, [round(p, 3) for p in step.posterior]
        ((1, 1), [0.018, 0.018, 0.965, 0.0])
        """
        held = self._held_at(cell, goal_space)
        if held is None:
            return None
        here, evidence = held
        lik, post, _ = align_one(
            self.layout,
            here,
            evidence,
            prior_list(prior),
            self.config,
            self._table,
            mask_list(mask),
            stacklevel=2,
        )
        return StepAlignment(evidence.goals[evidence.goal], lik, post)

    def _held_at(
        self, cell: Cell | Sequence[int], goal_space: Sequence[Cell] | Sequence[Sequence[int]]
    ) -> tuple[Cell, Evidence] | None:
        """``(s, what the step holds of the current goal space)``, or ``None`` (closing the
        step) when it is closed, ``s`` is ``g*``, or ``g*`` left the goal space."""
        if self._goal is None:
            return None
        here = cell_tuple(self.layout, cell, "cell")
        if here == self._goal:
            self.close(CloseReason.GOAL_REACHED)
            return None
        space = tuple(goal_space) if type(goal_space) is list else goal_space
        if not (
            type(space) is tuple
            and all(type(g) is tuple for g in space)
            and space == self._space_seen
        ):
            # A new goal space (G changes only when an object is grabbed or unloaded).
            goals = tuple(cell_tuple(self.layout, g, "goal_space") for g in goal_space)
            if self._goal not in goals:
                self.close(CloseReason.GOAL_LEFT)
                return None
            held = tuple(g for g in self._goals if g in goals)
            weights = [self._belief[g] for g in held]
            if len(held) < len(self._goals):
                total = 0.0
                for w in weights:
                    total += w
                weights = [w / total for w in weights]
            self._space_seen = goals
            self._held = Evidence(held, weights, held.index(self._goal))
        return here, self._held

    def _forget_space(self) -> None:
        """Drop the goal space last seen, and what the open step held of it."""
        self._space_seen = None
        self._held = _NOTHING_HELD

    def close(self, reason: CloseReason = CloseReason.CLOSED) -> None:
        """End the open SH step (no-op while closed); the belief is kept for ``accumulate``."""
        if self._goal is not None:
            self._goal = None
            self.opened_at = None
            self.close_reason = reason
            self._forget_space()

    def reset(self) -> None:
        """Close and forget the evidence history (call at the start of an episode)."""
        self.close()
        self._belief = {}
        self._goals = ()
        self.close_reason = None
