"""Bayesian goal inference and the aligned posterior, batched in numpy (paper Eqs. 1–3).

Every function works on one state or on arrays of states (leading axes broadcast). Cells are
integer coordinates ``(..., 2)``; from a batched :class:`~shared_autonomy.env.WorldState` use
``tables.cells[state.cell]``. The one-state path (:mod:`shared_autonomy.inference.one_state`)
gives bit-identical numbers.

>>> from shared_autonomy.env import load_layout
>>> out = align(load_layout("paper"), (0, 0), 0, [(1, 1), (1, 0), (1, 4)],
...             [0.142, 0.673, 0.087, 0.098])
>>> int(out.goal), out.posterior.round(3).tolist()
(0, [0.588, 0.051, 0.361, 0.0])
"""

from __future__ import annotations

import warnings
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from shared_autonomy.env import geometry
from shared_autonomy.env.actions import DELTAS, N_ACTIONS, Action
from shared_autonomy.env.layout import Layout
from shared_autonomy.env.world import WorldTables
from shared_autonomy.errors import ConfigError, InvalidActionError
from shared_autonomy.inference.checks import (
    BoolArray,
    FloatArray,
    IntArray,
    band_text,
    cells_array,
    check_beta,
    check_distinct,
    check_inside,
    in_band,
    layout_of,
    probs_array,
)
from shared_autonomy.inference.config import (
    DEFAULT_CONFIG,
    PAPER_BETA,
    DegeneratePosteriorWarning,
    InferenceConfig,
)
from shared_autonomy.inference.weights import FAR, fold, sum4, sum_last, weight_table

_DELTA_R = DELTAS[:, 0].copy()
_DELTA_T = DELTAS[:, 1].copy()


def manhattan(a: ArrayLike, b: ArrayLike) -> IntArray:
    """Manhattan distance ``|Δr| + |Δθ|`` between cells ``(..., 2)`` (broadcast).

    >>> manhattan((0, 1), [(1, 1), (1, 0), (1, 4)]).tolist()
    [1, 2, 4]
    """
    return geometry.manhattan_many(cells_array(a, "a"), cells_array(b, "b"))


def successor(band: Layout | WorldTables, cells: ArrayLike, actions: ArrayLike) -> IntArray:
    """The cells ``s ⊕ a`` reached by ``actions`` from ``cells``, ``(..., 2)``.

    Raises:
        InvalidActionError: an action is outside 0..3 or leaves the band.

    >>> from shared_autonomy.env import load_layout
    >>> successor(load_layout("paper"), [(0, 0), (0, 0)], [Action.L, Action.F]).tolist()
    [[0, 1], [1, 0]]
    """
    layout = layout_of(band)
    start = cells_array(cells, "cells")
    check_inside(layout, start, "cells")
    codes = np.asarray(actions)
    if codes.dtype.kind not in "iu" or np.any((codes < 0) | (codes >= N_ACTIONS)):
        raise InvalidActionError(f"actions = {codes.tolist()} must be action codes 0..3")
    target = geometry.next_cells(start, codes)
    inside = in_band(layout, target)
    if not inside.all():
        where = tuple(int(i) for i in np.argwhere(~inside)[0])
        cell = np.broadcast_to(start, target.shape)[where].tolist()
        action = Action(int(np.broadcast_to(codes, inside.shape)[where]))
        raise InvalidActionError(
            f"action {action.name} is impermissible at cell {cell}: it leaves the band of "
            f"{band_text(layout)}"
        )
    return target


def action_masks(band: Layout | WorldTables, cells: ArrayLike) -> BoolArray:
    """Permissible actions at ``cells``: those that stay inside the band, ``(..., 4)``.

    >>> from shared_autonomy.env import load_layout
    >>> action_masks(load_layout("paper"), (0, 0)).tolist()
    [True, True, True, False]
    """
    layout = layout_of(band)
    start = cells_array(cells, "cells")
    return in_band(layout, start[..., None, :] + DELTAS)


def goal_probabilities(
    next_cells: ArrayLike,
    goals: ArrayLike,
    beta: float = PAPER_BETA,
    goal_mask: ArrayLike | None = None,
) -> FloatArray:
    """Eq. 2: ``p(g | aH, s) ∝ exp(β · M(s ⊕ aH, g))`` over the goals, ``(..., G)``.

    Args:
        next_cells: the cells ``s ⊕ aH`` the human's actions lead to, ``(..., 2)``.
        goals: the goal space, ``(G, 2)`` or per state ``(..., G, 2)``, in a fixed order.
        beta: Boltzmann noise factor, ``β ≤ 0``.
        goal_mask: which of the ``G`` goals belong to each state's goal space, ``(..., G)``
            (for batches with different goal spaces); excluded goals get probability 0.
            A state without any goal gets all zeros.

    >>> goal_probabilities((0, 1), [(1, 1), (1, 0), (1, 4)]).round(3).tolist()
    [0.879, 0.119, 0.002]
    """
    beta = check_beta(beta)
    reached = cells_array(next_cells, "next_cells")
    candidates = cells_array(goals, "goals")
    if candidates.ndim < 2:
        raise ConfigError(f"goals has shape {candidates.shape}; expected (G, 2) or (..., G, 2)")
    check_distinct(candidates, goal_mask)
    # geometry.manhattan_many written out by column: its sum over the length-2 axis is ~7x
    # slower on a batch of 4,096 states (the same integers either way).
    distance = np.abs(reached[..., None, 0] - candidates[..., 0]) + np.abs(
        reached[..., None, 1] - candidates[..., 1]
    )
    member = (
        np.ones(distance.shape, dtype=np.bool_)
        if goal_mask is None
        else np.broadcast_to(np.asarray(goal_mask, dtype=np.bool_), distance.shape)
    )
    if distance.shape[-1] == 0:
        return np.zeros(distance.shape)
    nearest = fold(np.minimum, np.where(member, distance, FAR))
    excess = np.where(member, distance - nearest, 0)
    table, _ = weight_table(beta, int(excess.max()) + 1)
    weights = np.where(member, table[excess], 0.0)
    total = sum_last(weights)
    probs: FloatArray = np.divide(weights, total, out=np.zeros_like(weights), where=total > 0)
    return probs


def infer_goal(goal_probs: ArrayLike) -> IntArray:
    """The evidence ``g* = argmax_g p(g | aH, s)`` as an index into the goals, ``(...,)``.

    Ties go to the first goal in the given order; a state whose probabilities are all 0
    (an empty goal space) gets −1.

    >>> infer_goal([[0.2, 0.4, 0.4], [0.0, 0.0, 0.0]]).tolist()
    [1, -1]
    """
    probs = np.asarray(goal_probs, dtype=np.float64)
    if probs.ndim == 0 or probs.shape[-1] == 0:
        return np.full(probs.shape[:-1] if probs.ndim else (), -1, dtype=np.int64)
    # First maximum, as a loop over the (few) goals: argmax over a short last axis is slow.
    top = probs[..., 0].copy()
    index = np.zeros(top.shape, dtype=np.int64)
    for k in range(1, probs.shape[-1]):
        better = probs[..., k] > top
        np.copyto(index, k, where=better)
        np.maximum(top, probs[..., k], out=top)
    np.copyto(index, -1, where=~(top > 0))
    return index


def likelihoods(
    band: Layout | WorldTables,
    cells: ArrayLike,
    goal: ArrayLike,
    beta: float = PAPER_BETA,
    mask: ArrayLike | None = None,
) -> FloatArray:
    """Eq. 3: ``p(g* | a, s) ∝ exp(β · M(s ⊕ a, g*))`` over the actions, ``(..., 4)``.

    Normalised over the permissible actions (those staying inside the band, and allowed by
    ``mask`` if given); exactly 0 for the others. ``cells`` ``(..., 2)`` and ``goal``
    ``(..., 2)`` broadcast.

    >>> from shared_autonomy.env import load_layout
    >>> likelihoods(load_layout("paper"), (0, 0), (1, 1)).round(3).tolist()
    [0.495, 0.009, 0.495, 0.0]
    """
    layout = layout_of(band)
    beta = check_beta(beta)
    start = cells_array(cells, "cells")
    check_inside(layout, start, "cells")
    target_goal = cells_array(goal, "goal")
    check_inside(layout, target_goal, "goal")
    # Rows and columns apart, each (..., 4): numpy is slow on reductions over a length-2 axis.
    rows = start[..., 0:1] + _DELTA_R
    cols = start[..., 1:2] + _DELTA_T
    lo, hi = layout.sectors
    allowed = (rows >= 0) & (rows < layout.rings) & (cols >= lo) & (cols <= hi)
    if mask is not None:
        allowed = allowed & np.asarray(mask, dtype=np.bool_)
    distance = np.abs(rows - target_goal[..., 0:1]) + np.abs(cols - target_goal[..., 1:2])
    allowed = np.broadcast_to(allowed, distance.shape)
    distance = np.where(allowed, distance, FAR)
    nearest = np.minimum(
        np.minimum(distance[..., 0], distance[..., 1]),
        np.minimum(distance[..., 2], distance[..., 3]),
    )[..., None]
    excess = np.where(allowed, distance - nearest, 0)
    table, _ = weight_table(beta, int(excess.max(initial=0)) + 1)
    weights = np.where(allowed, table[excess], 0.0)
    total = sum4(weights)
    result: FloatArray = np.divide(weights, total, out=np.zeros_like(weights), where=total > 0)
    return result


def goal_likelihoods(
    band: Layout | WorldTables,
    cells: ArrayLike,
    goals: ArrayLike,
    beta: float = PAPER_BETA,
    mask: ArrayLike | None = None,
) -> FloatArray:
    """Eq. 3 for every goal at once: ``p(g | a, s)``, ``(..., G, 4)``.

    >>> from shared_autonomy.env import load_layout
    >>> goal_likelihoods(load_layout("paper"), (0, 0), [(1, 1), (0, -2)]).round(3).tolist()
    [[0.495, 0.009, 0.495, 0.0], [0.018, 0.965, 0.018, 0.0]]
    """
    start = cells_array(cells, "cells")
    extra_mask = None if mask is None else np.asarray(mask, dtype=np.bool_)[..., None, :]
    return likelihoods(band, start[..., None, :], goals, beta, extra_mask)


def mix_likelihoods(goal_weights: ArrayLike, per_goal: ArrayLike) -> FloatArray:
    """``Σ_g w(g) · p(g | a, s)``: the marginal likelihood of each action, ``(..., 4)``.

    ``goal_weights`` ``(..., G)`` is ``p(g | history)``; ``per_goal`` ``(..., G, 4)`` comes
    from :func:`goal_likelihoods`.

    >>> mix_likelihoods([0.5, 0.5], [[1.0, 0.0, 0.0, 0.0], [0.0, 0.5, 0.5, 0.0]]).tolist()
    [0.5, 0.25, 0.25, 0.0]
    """
    weights = np.asarray(goal_weights, dtype=np.float64)
    table = np.asarray(per_goal, dtype=np.float64)
    mixed: FloatArray = sum_last(weights[..., :, None] * table, axis=-2)[..., 0, :]
    return mixed


def posterior(prior: ArrayLike, likelihood: ArrayLike) -> FloatArray:
    """Eq. 1: ``π_sh(a) ∝ p(g* | a, s) · π0(a | s)``, renormalised, ``(..., 4)``.

    A state where every action has zero joint mass (the prior sits only on actions the
    likelihood rules out) gets the likelihood, renormalised, with a
    :class:`DegeneratePosteriorWarning`: a distribution on permissible actions only (the prior
    where the likelihood is all zero too); never NaN.

    >>> posterior([0.142, 0.673, 0.087, 0.098], [0.495, 0.009, 0.495, 0.0]).round(2).tolist()
    [0.59, 0.05, 0.36, 0.0]
    """
    prior_array = probs_array(prior)
    lik = probs_array(likelihood, "likelihood")
    joint = prior_array * lik
    total = sum4(joint)
    good = total > 0
    evidence = sum4(lik)
    with_evidence = evidence > 0  # else no evidence either: the prior as it is
    fallback = np.where(with_evidence, lik / np.where(with_evidence, evidence, 1.0), prior_array)
    result: FloatArray = np.where(good, joint / np.where(good, total, 1.0), fallback)
    if not good.all():
        bad = int(np.size(good) - np.count_nonzero(good))
        warnings.warn(
            DegeneratePosteriorWarning(
                f"{bad} state(s) had no posterior mass on any permissible action "
                "(the prior sits on actions the likelihood rules out): returned the likelihood"
            ),
            stacklevel=2,
        )
    return result


def update_goal_belief(
    belief: ArrayLike | None,
    evidence: ArrayLike,
    hazard: float,
    goal_mask: ArrayLike | None = None,
) -> FloatArray:
    """One recursive-Bayes update of ``p(g | history)`` by a direct human action, ``(..., G)``.

    The belief is restricted to the current goal space (uniform if nothing of it is left),
    mixed with the uniform distribution by the goal-switch ``hazard``, multiplied by the
    action's Eq.-2 factor ``evidence`` (:func:`goal_probabilities`) and renormalised. With
    ``hazard = 1`` or no ``belief`` it is Eq. 2 (up to rounding), the paper's single-action rule.

    >>> update_goal_belief([0.5, 0.5], [0.8, 0.2], hazard=0.0).round(3).tolist()
    [0.8, 0.2]
    >>> update_goal_belief([0.9, 0.1], [0.2, 0.8], hazard=0.0).round(3).tolist()
    [0.692, 0.308]
    """
    if not 0.0 <= hazard <= 1.0:
        raise ConfigError(f"hazard = {hazard} must be a probability in [0, 1]")
    factor = np.asarray(evidence, dtype=np.float64)
    member = (
        np.ones(factor.shape, dtype=np.bool_)
        if goal_mask is None
        else np.broadcast_to(np.asarray(goal_mask, dtype=np.bool_), factor.shape)
    )
    count = member.sum(axis=-1, keepdims=True)
    uniform = np.divide(member, count, out=np.zeros(factor.shape), where=count > 0)
    if belief is None:
        kept = uniform
    else:
        restricted = np.where(member, np.asarray(belief, dtype=np.float64), 0.0)
        mass = sum_last(restricted)
        kept = np.where(mass > 0, restricted / np.where(mass > 0, mass, 1.0), uniform)
    predicted = (1.0 - hazard) * kept + hazard * uniform
    joint = predicted * np.where(member, factor, 0.0)
    total = sum_last(joint)
    fallback = np.where(member, factor, 0.0)
    fallback_total = sum_last(fallback)
    updated: FloatArray = np.where(
        total > 0,
        joint / np.where(total > 0, total, 1.0),
        np.divide(fallback, fallback_total, out=np.zeros(factor.shape), where=fallback_total > 0),
    )
    return updated


class Alignment(NamedTuple):
    """The batched result of :func:`align`."""

    goal: IntArray
    """Index of ``g*`` into the goals, ``(...,)``."""
    goal_probs: FloatArray
    """``p(g | aH, s)`` (Eq. 2), or the accumulated belief when one was given, ``(..., G)``."""
    likelihoods: FloatArray
    """Eq. 3 for ``g*`` (argmax mode) or the goal-marginal likelihood, ``(..., 4)``."""
    posterior: FloatArray
    """The aligned policy π_sh (Eq. 1), ``(..., 4)``."""
    action: IntArray
    """The aligned action ``argmax π_sh`` (first maximum), ``(...,)``."""


def align(
    band: Layout | WorldTables,
    cells: ArrayLike,
    human_actions: ArrayLike,
    goals: ArrayLike,
    prior: ArrayLike,
    config: InferenceConfig | None = None,
    *,
    goal_mask: ArrayLike | None = None,
    mask: ArrayLike | None = None,
    belief: ArrayLike | None = None,
) -> Alignment:
    """Algorithm 1, lines 4–10, batched: infer ``g*`` from ``aH`` and align π0 to it.

    Args:
        band: the layout (or its tables) whose band defines permissibility.
        cells: current cells ``s``, ``(..., 2)``.
        human_actions: direct human actions ``aH``, ``(...,)``; each must be permissible.
        goals: goal space ``(G, 2)`` or ``(..., G, 2)``; ``goal_mask`` ``(..., G)`` selects
            each state's members when the batch's goal spaces differ.
        prior: π0, ``(..., 4)``.
        config: β and the mode; the default is the paper's rule.
        mask: extra action mask ``(..., 4)``, ANDed with the band's.
        belief: ``p(g | history)`` ``(..., G)`` to use instead of Eq. 2 from this action
            (from :func:`update_goal_belief`).

    Raises:
        ConfigError: a state has an empty goal space, or lists a goal twice among its members.
        LayoutError: a goal is outside the band (a padding entry that ``goal_mask`` leaves out
            too: pad with any cell of the band).
        InvalidActionError: a human action leaves the band.

    >>> from shared_autonomy.env import load_layout
    >>> out = align(load_layout("paper"), [(0, 0), (0, 0)], [0, 1], [(1, 1), (1, 0), (1, 4)],
    ...             [0.142, 0.673, 0.087, 0.098])
    >>> out.goal.tolist(), out.action.tolist()     # aH = R points at [1, 0]: the aligned F
    ([0, 1], [0, 2])
    """
    config = config or DEFAULT_CONFIG
    start = cells_array(cells, "cells")
    candidates = cells_array(goals, "goals")
    check_inside(layout_of(band), candidates, "goals")
    reached = successor(band, start, human_actions)
    if belief is None:
        probs = goal_probabilities(reached, candidates, config.beta, goal_mask)
    else:
        probs = np.asarray(belief, dtype=np.float64)
        if goal_mask is not None:
            probs = np.where(np.asarray(goal_mask, dtype=np.bool_), probs, 0.0)
    goal = infer_goal(probs)
    if np.any(goal < 0):
        row = tuple(int(i) for i in np.argwhere(goal < 0)[0])
        raise ConfigError(
            f"the goal space of state {list(row)} is empty: short-horizon fine-tuning needs at "
            "least one goal (the episode is over when G is empty)"
        )
    if config.mode == "argmax":
        chosen = np.take_along_axis(
            np.broadcast_to(candidates, (*probs.shape, 2)), goal[..., None, None], axis=-2
        )[..., 0, :]
        lik = likelihoods(band, start, chosen, config.beta, mask)
    else:
        lik = mix_likelihoods(probs, goal_likelihoods(band, start, candidates, config.beta, mask))
    post = posterior(prior, lik)
    return Alignment(goal, probs, lik, post, post.argmax(axis=-1))
