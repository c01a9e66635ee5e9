"""Block VII, short-horizon fine-tuning: Bayesian goal inference and the aligned posterior.

Paper §3.1 and Algorithm 1, lines 4–10. A direct human action ``aH`` at state ``s`` is
evidence about the human's intended goal among the goal space ``G`` (cells ``(r, θ)``):

* goal inference, Eq. 2: ``p(g | aH, s) ∝ exp(β · M(s ⊕ aH, g))`` for ``g ∈ G``, with ``M``
  the Manhattan distance ``|Δr| + |Δθ|`` between cells (the band has no wrap-around) and
  ``β ≤ 0``; the evidence is ``g* = argmax_g p(g | aH, s)``;
* likelihoods, Eq. 3: ``p(g* | a, s) ∝ exp(β · M(s ⊕ a, g*))``, normalised over the
  permissible actions ``a`` (those that stay inside the band), exactly 0 for the others;
* the aligned policy, Eq. 1: ``π_sh(a | g*, s) ∝ p(g* | a, s) · π0(a | s)``.

The §7.1 worked example (the paper prints the posterior as [0.589, 0.051, 0.36, 0], from
its prior before rounding to the three digits it shows):

>>> from shared_autonomy.env import load_layout
>>> step = explain_step(load_layout("paper"), (0, 0), 0, [(1, 1), (1, 0), (1, 4)],
...                     prior=[0.142, 0.673, 0.087, 0.098])
>>> step.goal, [round(p, 3) for p in step.likelihoods], [round(p, 3) for p in step.posterior]
((1, 1), [0.495, 0.009, 0.495, 0.0], [0.588, 0.051, 0.361, 0.0])
>>> step.action                       # L: the human's direction, although π0 preferred R
0

Tie rules, deterministic: ``g*`` is the *first* goal, in the order ``G`` was given, with the
highest probability (equal distances give bit-identical probabilities); the aligned action
is the first action code with the highest posterior.

Every function works on one state or on arrays of states (leading axes broadcast). Cells
are integer coordinates ``(..., 2)``; from a batched :class:`~shared_autonomy.env.WorldState`
use ``tables.cells[state.cell]``. :func:`explain_step` and :class:`ShortHorizonStep` take a
faster pure-Python path for one state that gives bit-identical numbers to the numpy path
(both read the Boltzmann weights from one shared table and sum in the same order).

Beyond the paper, as options of :class:`InferenceConfig` (the paper's rule is the default):
``accumulate`` keeps a belief over goals across direct actions by recursive Bayes with a
goal-switch ``hazard`` (:func:`update_goal_belief`), and ``mode="marginal"`` replaces the
argmax evidence by the marginal ``Σ_g p(g | history) · p(g | a, s) · π0(a | s)``.

The short-horizon step of §3.3 is :class:`ShortHorizonStep`: it opens at a direct human
action, holds ``g*`` and recomputes the posterior at each new state, and closes at the next
direct action, when ``g*`` is reached, or when ``g*`` leaves the goal space.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum
from typing import Any, Literal, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shared_autonomy.env.actions import DELTAS, N_ACTIONS, Action
from shared_autonomy.env.layout import Cell, Layout
from shared_autonomy.env.world import WorldTables
from shared_autonomy.errors import ConfigError, InvalidActionError, LayoutError

IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]
FloatArray = NDArray[np.float64]

#: The paper's Boltzmann noise factor (§7.1): with it the worked example comes out.
PAPER_BETA = -2.0

_DELTA_LIST: tuple[tuple[int, int], ...] = tuple((int(r), int(t)) for r, t in DELTAS)
_DELTA_R = DELTAS[:, 0].copy()
_DELTA_T = DELTAS[:, 1].copy()
_FAR = np.iinfo(np.int64).max // 4


class DegeneratePosteriorWarning(UserWarning):
    """The posterior had no mass on any permissible action; the prior was returned instead."""


@dataclass(frozen=True)
class InferenceConfig:
    """Settings of the short-horizon fine-tuning; the defaults are the paper's rule (§3.1)."""

    beta: float = PAPER_BETA
    """Boltzmann noise factor β ≤ 0 of Eqs. 2–3 (paper §7.1: −2); β = 0 ignores the human."""
    mode: Literal["argmax", "marginal"] = "argmax"
    """``argmax``: the evidence ``g*`` (paper); ``marginal``: ``Σ_g p(g | history) p(g | a, s)``."""
    accumulate: bool = False
    """Carry the goal belief over successive direct actions by recursive Bayes (ours, not paper)."""
    hazard: float = 0.1
    """With ``accumulate``: chance the human switched goal between two direct actions (ours)."""

    def __post_init__(self) -> None:
        if not (isinstance(self.beta, int | float) and math.isfinite(self.beta)):
            raise ConfigError(f"beta = {self.beta!r} must be a finite number <= 0 (paper: -2)")
        if self.beta > 0:
            raise ConfigError(
                f"beta = {self.beta} must be <= 0: a positive β would make the human prefer "
                "far goals (paper §3.1 takes β in R^-, default -2)"
            )
        if self.mode not in ("argmax", "marginal"):
            raise ConfigError(f"mode = {self.mode!r} must be 'argmax' (the paper) or 'marginal'")
        if not (isinstance(self.hazard, int | float) and 0.0 <= self.hazard <= 1.0):
            raise ConfigError(f"hazard = {self.hazard!r} must be a probability in [0, 1]")


_DEFAULT_CONFIG = InferenceConfig()

# --------------------------------------------------------------------------- weight table

_TABLES: dict[float, tuple[FloatArray, list[float]]] = {}


def _weight_table(beta: float, needed: int) -> tuple[FloatArray, list[float]]:
    """``exp(β · k)`` for ``k = 0, 1, …`` (at least ``needed`` entries), as array and list.

    Both the numpy and the pure-Python paths read their Boltzmann weights from this one
    table, which is why they agree to the bit. A table only ever grows by appending, so an
    entry never changes once computed.
    """
    entry = _TABLES.get(beta)
    if entry is not None and entry[0].shape[0] >= needed:
        return entry
    old = entry[0] if entry is not None else np.empty(0)
    size = max(64, old.shape[0])
    while size < needed:
        size *= 2
    table = np.concatenate([old, np.exp(beta * np.arange(old.shape[0], size, dtype=np.float64))])
    table.setflags(write=False)
    if len(_TABLES) >= 64:
        _TABLES.clear()
    entry = (table, table.tolist())
    _TABLES[beta] = entry
    return entry


def _check_beta(beta: float) -> float:
    beta = float(beta)
    if not math.isfinite(beta) or beta > 0:
        raise ConfigError(f"beta = {beta} must be a finite number <= 0 (paper: -2)")
    return beta


def _reduce(ufunc: np.ufunc, values: NDArray[Any], axis: int = -1) -> NDArray[Any]:
    """``ufunc`` folded left to right over a short ``axis`` (goals), keeping it as length 1.

    Not ``values.sum(axis)``: numpy's pairwise summation adds more than 8 terms in another
    order than the pure-Python path (breaking their bit-for-bit agreement), and reductions
    over a short last axis are several times slower than this loop of whole-column operations.
    """
    moved = np.moveaxis(values, axis, 0)
    out = moved[0, ...].copy()
    for k in range(1, moved.shape[0]):
        ufunc(out, moved[k, ...], out=out)
    return np.expand_dims(out, axis)


def _last_sum(values: FloatArray, axis: int = -1) -> FloatArray:
    total: FloatArray = _reduce(np.add, values, axis)
    return total


def _sum4(values: FloatArray) -> FloatArray:
    """Sum over the last axis of length 4, left to right (as the pure-Python path adds)."""
    total: FloatArray = (values[..., 0] + values[..., 1] + values[..., 2] + values[..., 3])[
        ..., None
    ]
    return total


# --------------------------------------------------------------------------- validation


def _layout_of(band: Layout | WorldTables) -> Layout:
    if isinstance(band, WorldTables):
        return band.layout
    if isinstance(band, Layout):
        return band
    raise ConfigError(
        f"band = {band!r} must be a Layout or WorldTables (load_layout(...) gives one)"
    )


def _band_text(layout: Layout) -> str:
    return (
        f"layout {layout.name!r} (r in 0..{layout.rings - 1}, "
        f"θ in {layout.sectors[0]}..{layout.sectors[1]})"
    )


def _cells_array(value: ArrayLike, name: str) -> IntArray:
    array = np.asarray(value)
    if array.ndim == 0 or array.shape[-1] != 2:
        raise ConfigError(f"{name} has shape {array.shape}; expected (..., 2) cells [r, θ]")
    if array.dtype.kind in "iu":
        return array.astype(np.int64, copy=False)
    if array.dtype.kind == "f" and np.all(np.isfinite(array)) and np.all(array == np.round(array)):
        return array.astype(np.int64)
    raise ConfigError(f"{name} must hold integer cell coordinates [r, θ]; got dtype {array.dtype}")


def _inside(layout: Layout, cells: IntArray) -> BoolArray:
    lo, hi = layout.sectors
    r, t = cells[..., 0], cells[..., 1]
    inside: BoolArray = (r >= 0) & (r < layout.rings) & (t >= lo) & (t <= hi)
    return inside


def _check_inside(layout: Layout, cells: IntArray, name: str) -> None:
    inside = _inside(layout, cells)
    if not inside.all():
        where = tuple(int(i) for i in np.argwhere(~inside)[0])
        label = name if not where else f"{name}[{', '.join(map(str, where))}]"
        raise LayoutError(
            f"{label} = {cells[where].tolist()} is outside the band of {_band_text(layout)}"
        )


def _prior_array(prior: ArrayLike, name: str = "prior") -> FloatArray:
    array = np.asarray(prior, dtype=np.float64)
    if array.ndim == 0 or array.shape[-1] != N_ACTIONS:
        raise ConfigError(
            f"{name} has shape {array.shape}; expected (..., {N_ACTIONS}): one probability "
            "per action L, R, F, B"
        )
    if not np.all(np.isfinite(array)) or np.any(array < 0):
        raise ConfigError(f"{name} must hold finite, non-negative probabilities")
    return array


# --------------------------------------------------------------------------- batched numpy API


def manhattan(a: ArrayLike, b: ArrayLike) -> IntArray:
    """Manhattan distance ``|Δr| + |Δθ|`` between cells ``(..., 2)`` (broadcast).

    >>> manhattan((0, 1), [(1, 1), (1, 0), (1, 4)]).tolist()
    [1, 2, 4]
    """
    diff = _cells_array(a, "a") - _cells_array(b, "b")
    distance: IntArray = np.abs(diff).sum(axis=-1)
    return distance


def successor(band: Layout | WorldTables, cells: ArrayLike, actions: ArrayLike) -> IntArray:
    """The cells ``s ⊕ a`` reached by ``actions`` from ``cells``, ``(..., 2)``.

    Raises:
        InvalidActionError: an action is outside 0..3 or leaves the band.

    >>> from shared_autonomy.env import load_layout
    >>> successor(load_layout("paper"), [(0, 0), (0, 0)], [Action.L, Action.F]).tolist()
    [[0, 1], [1, 0]]
    """
    layout = _layout_of(band)
    start = _cells_array(cells, "cells")
    _check_inside(layout, start, "cells")
    codes = np.asarray(actions)
    if codes.dtype.kind not in "iu" or np.any((codes < 0) | (codes >= N_ACTIONS)):
        raise InvalidActionError(f"actions = {codes.tolist()} must be action codes 0..3")
    codes = codes.astype(np.int64, copy=False)
    target: IntArray = start + DELTAS[codes]
    inside = _inside(layout, target)
    if not inside.all():
        where = tuple(int(i) for i in np.argwhere(~inside)[0])
        cell = np.broadcast_to(start, target.shape)[where].tolist()
        action = Action(int(np.broadcast_to(codes, inside.shape)[where]))
        raise InvalidActionError(
            f"action {action.name} is impermissible at cell {cell}: it leaves the band of "
            f"{_band_text(layout)}"
        )
    return target


def action_masks(band: Layout | WorldTables, cells: ArrayLike) -> BoolArray:
    """Permissible actions at ``cells``: those that stay inside the band, ``(..., 4)``.

    >>> from shared_autonomy.env import load_layout
    >>> action_masks(load_layout("paper"), (0, 0)).tolist()
    [True, True, True, False]
    """
    layout = _layout_of(band)
    start = _cells_array(cells, "cells")
    return _inside(layout, start[..., None, :] + DELTAS)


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
    beta = _check_beta(beta)
    reached = _cells_array(next_cells, "next_cells")
    candidates = _cells_array(goals, "goals")
    if candidates.ndim < 2:
        raise ConfigError(f"goals has shape {candidates.shape}; expected (G, 2) or (..., G, 2)")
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
    nearest = _reduce(np.minimum, np.where(member, distance, _FAR))
    excess = np.where(member, distance - nearest, 0)
    table, _ = _weight_table(beta, int(excess.max()) + 1)
    weights = np.where(member, table[excess], 0.0)
    total = _last_sum(weights)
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
    layout = _layout_of(band)
    beta = _check_beta(beta)
    start = _cells_array(cells, "cells")
    _check_inside(layout, start, "cells")
    target_goal = _cells_array(goal, "goal")
    # Rows and columns apart, each (..., 4): numpy is slow on reductions over a length-2 axis.
    rows = start[..., 0:1] + _DELTA_R
    cols = start[..., 1:2] + _DELTA_T
    lo, hi = layout.sectors
    allowed = (rows >= 0) & (rows < layout.rings) & (cols >= lo) & (cols <= hi)
    if mask is not None:
        allowed = allowed & np.asarray(mask, dtype=np.bool_)
    distance = np.abs(rows - target_goal[..., 0:1]) + np.abs(cols - target_goal[..., 1:2])
    allowed = np.broadcast_to(allowed, distance.shape)
    distance = np.where(allowed, distance, _FAR)
    nearest = np.minimum(
        np.minimum(distance[..., 0], distance[..., 1]),
        np.minimum(distance[..., 2], distance[..., 3]),
    )[..., None]
    excess = np.where(allowed, distance - nearest, 0)
    table, _ = _weight_table(beta, int(excess.max(initial=0)) + 1)
    weights = np.where(allowed, table[excess], 0.0)
    total = _sum4(weights)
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
    start = _cells_array(cells, "cells")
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
    mixed: FloatArray = _last_sum(weights[..., :, None] * table, axis=-2)[..., 0, :]
    return mixed


def posterior(prior: ArrayLike, likelihood: ArrayLike) -> FloatArray:
    """Eq. 1: ``π_sh(a) ∝ p(g* | a, s) · π0(a | s)``, renormalised, ``(..., 4)``.

    A state where every action has zero joint mass (the prior sits only on actions the
    likelihood rules out) gets its prior back, with a :class:`DegeneratePosteriorWarning`;
    the result is never NaN.

    >>> posterior([0.142, 0.673, 0.087, 0.098], [0.495, 0.009, 0.495, 0.0]).round(2).tolist()
    [0.59, 0.05, 0.36, 0.0]
    """
    prior_array = _prior_array(prior)
    lik = _prior_array(likelihood, "likelihood")
    joint = prior_array * lik
    total = _sum4(joint)
    good = total > 0
    result: FloatArray = np.where(good, joint / np.where(good, total, 1.0), prior_array)
    if not good.all():
        bad = int(np.size(good) - np.count_nonzero(good))
        warnings.warn(
            DegeneratePosteriorWarning(
                f"{bad} state(s) had no posterior mass on any permissible action "
                "(the prior sits on actions the likelihood rules out): returned the prior"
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
        mass = _last_sum(restricted)
        kept = np.where(mass > 0, restricted / np.where(mass > 0, mass, 1.0), uniform)
    predicted = (1.0 - hazard) * kept + hazard * uniform
    joint = predicted * np.where(member, factor, 0.0)
    total = _last_sum(joint)
    fallback = np.where(member, factor, 0.0)
    fallback_total = _last_sum(fallback)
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
        ConfigError: a state has an empty goal space.
        InvalidActionError: a human action leaves the band.

    >>> from shared_autonomy.env import load_layout
    >>> out = align(load_layout("paper"), [(0, 0), (0, 0)], [0, 1], [(1, 1), (1, 0), (1, 4)],
    ...             [0.142, 0.673, 0.087, 0.098])
    >>> out.goal.tolist(), out.action.tolist()     # aH = R points at [1, 0]: the aligned F
    ([0, 1], [0, 2])
    """
    config = config or _DEFAULT_CONFIG
    start = _cells_array(cells, "cells")
    candidates = _cells_array(goals, "goals")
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


# --------------------------------------------------------------------------- one state, fast


def _fast_goal_probs(
    cell: Cell, goals: Sequence[Cell], table: list[float]
) -> tuple[list[float], int]:
    """Eq. 2 for one state (``cell`` is ``s ⊕ aH``) and the index of its first maximum."""
    r, t = cell
    distance = [abs(r - g[0]) + abs(t - g[1]) for g in goals]
    nearest = min(distance)
    weights = [table[d - nearest] for d in distance]
    total = 0.0
    for w in weights:
        total += w
    probs = [w / total for w in weights]
    return probs, probs.index(max(probs))


def _fast_likelihoods(
    layout: Layout, cell: Cell, goal: Cell, table: list[float], mask: Sequence[bool] | None
) -> list[float]:
    """Eq. 3 for one state and one goal (unrolled over L, R, F, B: the per-decision path)."""
    r, t = cell
    gr, gt = goal
    lo, hi = layout.sectors
    far = _FAR
    along, across = abs(r - gr), abs(t - gt)
    d_l = along + abs(t + 1 - gt) if t < hi else far
    d_r = along + abs(t - 1 - gt) if t > lo else far
    d_f = abs(r + 1 - gr) + across if r + 1 < layout.rings else far
    d_b = abs(r - 1 - gr) + across if r > 0 else far
    if mask is not None:
        d_l = d_l if mask[0] else far
        d_r = d_r if mask[1] else far
        d_f = d_f if mask[2] else far
        d_b = d_b if mask[3] else far
    nearest = min(d_l, d_r, d_f, d_b)
    if nearest == far:
        return [0.0, 0.0, 0.0, 0.0]
    w_l = 0.0 if d_l == far else table[d_l - nearest]
    w_r = 0.0 if d_r == far else table[d_r - nearest]
    w_f = 0.0 if d_f == far else table[d_f - nearest]
    w_b = 0.0 if d_b == far else table[d_b - nearest]
    # Left to right, as numpy's running sum adds them.
    total = w_l + w_r + w_f + w_b
    return [w_l / total, w_r / total, w_f / total, w_b / total]


def _fast_mix(goal_weights: Sequence[float], per_goal: Sequence[Sequence[float]]) -> list[float]:
    mixed = [0.0, 0.0, 0.0, 0.0]
    first = True
    for w, lik in zip(goal_weights, per_goal, strict=True):
        if first:
            mixed = [w * x for x in lik]
            first = False
        else:
            mixed = [m + w * x for m, x in zip(mixed, lik, strict=True)]
    return mixed


def _fast_posterior(prior: Sequence[float], lik: Sequence[float]) -> tuple[list[float], bool]:
    """Eq. 1 for one state; the flag says the prior was returned (no posterior mass)."""
    j_l, j_r, j_f, j_b = prior[0] * lik[0], prior[1] * lik[1], prior[2] * lik[2], prior[3] * lik[3]
    total = j_l + j_r + j_f + j_b
    if total > 0:
        return [j_l / total, j_r / total, j_f / total, j_b / total], False
    return list(prior), True


def _argmax4(values: Sequence[float]) -> int:
    best = 0
    for a in (1, 2, 3):
        if values[a] > values[best]:
            best = a
    return best


def _plain_list(value: ArrayLike) -> list[Any]:
    if isinstance(value, list):
        return value
    if isinstance(value, tuple):
        return list(value)
    values: Any = np.asarray(value).tolist()
    return values if isinstance(values, list) else [values]


def _prior_tuple(prior: ArrayLike) -> list[float]:
    values = _plain_list(prior)
    if len(values) != N_ACTIONS:
        raise ConfigError(
            f"prior has {len(values)} entries; expected {N_ACTIONS}: one per action L, R, F, B"
        )
    out = list(map(float, values))
    # One test for the common case: NaN or +inf anywhere makes the sum fail ``< inf``.
    if not (min(out) >= 0 and out[0] + out[1] + out[2] + out[3] < math.inf):
        for v in out:
            if not (v >= 0 and v != math.inf):
                raise ConfigError(f"prior = {out} must hold finite, non-negative probabilities")
    return out


def _mask_list(mask: ArrayLike | None) -> list[bool] | None:
    if mask is None:
        return None
    values = _plain_list(mask)
    if len(values) != N_ACTIONS:
        raise ConfigError(f"mask has {len(values)} entries; expected {N_ACTIONS} (L, R, F, B)")
    return list(map(bool, values))


def _cell_tuple(layout: Layout, value: Any, name: str) -> Cell:
    # The common case (a tuple of two ints inside the band) is checked without any call:
    # this sits on the per-decision path of the protocol.
    if type(value) is tuple and len(value) == 2:
        r, t = value
        if type(r) is int and type(t) is int and 0 <= r < layout.rings:
            lo, hi = layout.sectors
            if lo <= t <= hi:
                return value
    try:
        r, t = value
        cell = (int(r), int(t))
    except (TypeError, ValueError):
        raise ConfigError(f"{name} = {value!r} must be a cell [r, θ] of two integers") from None
    if cell != (r, t):
        raise ConfigError(f"{name} = {value!r} must be a cell [r, θ] of two integers")
    if not layout.contains(cell):
        raise LayoutError(f"{name} = {list(cell)} is outside the band of {_band_text(layout)}")
    return cell


def _goal_tuple(layout: Layout, goals: Any, name: str = "goals") -> tuple[Cell, ...]:
    if isinstance(goals, np.ndarray):
        goals = goals.tolist()
    cells = []
    rings = layout.rings
    lo, hi = layout.sectors
    for k, g in enumerate(goals):
        if type(g) is tuple and len(g) == 2:
            r, t = g
            if type(r) is int and type(t) is int and 0 <= r < rings and lo <= t <= hi:
                cells.append(g)
                continue
        cells.append(_cell_tuple(layout, g, f"{name}[{k}]"))
    if not cells:
        raise ConfigError(f"{name} is empty: short-horizon fine-tuning needs at least one goal")
    if len(set(cells)) != len(cells):
        raise ConfigError(f"{name} = {[list(c) for c in cells]} lists a cell twice")
    return tuple(cells)


def _human_next(layout: Layout, cell: Cell, human_action: Any) -> tuple[int, Cell]:
    if (type(human_action) is int or type(human_action) is Action) and 0 <= human_action < 4:
        code = int(human_action)
    elif isinstance(human_action, str | int | np.integer):
        code = int(
            Action.parse(human_action if isinstance(human_action, str) else int(human_action))
        )
    else:
        raise InvalidActionError(
            f"human action {human_action!r} is not one of L, R, F, B or a code 0..3"
        )
    dr, dt = _DELTA_LIST[code]
    reached = (cell[0] + dr, cell[1] + dt)
    if not layout.contains(reached):
        raise InvalidActionError(
            f"human action {Action(code).name} is impermissible at cell {list(cell)}: it leaves "
            f"the band of {_band_text(layout)}"
        )
    return code, reached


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
    """True when no permissible action had posterior mass and the prior was returned."""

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


def _align(
    layout: Layout,
    cell: Cell,
    goals: tuple[Cell, ...],
    weights: list[float],
    goal_index: int,
    prior: list[float],
    config: InferenceConfig,
    mask: list[bool] | None,
    stacklevel: int,
) -> tuple[list[float], list[float], bool]:
    """Eqs. 3 and 1 at ``cell`` given goal weights and ``g*`` (all validated):
    ``(likelihoods, posterior, degenerate)``. A degenerate posterior warns at the frame
    ``stacklevel`` levels above the caller of this function (1: that caller)."""
    _, table = _weight_table(config.beta, layout.rings + layout.n_sectors + 1)
    if config.mode == "argmax":
        lik = _fast_likelihoods(layout, cell, goals[goal_index], table, mask)
    else:
        per_goal = [_fast_likelihoods(layout, cell, g, table, mask) for g in goals]
        lik = _fast_mix(weights, per_goal)
    post, degenerate = _fast_posterior(prior, lik)
    if degenerate:
        warnings.warn(
            DegeneratePosteriorWarning(
                f"at cell {list(cell)} no permissible action has posterior mass (the prior "
                f"{prior} sits on actions the likelihood rules out): returned the prior"
            ),
            stacklevel=stacklevel + 1,
        )
    return lik, post, degenerate


def _explain(
    layout: Layout,
    cell: Cell,
    human_action: int,
    goals: tuple[Cell, ...],
    weights: list[float],
    goal_index: int,
    prior: list[float],
    config: InferenceConfig,
    mask: list[bool] | None,
) -> Explanation:
    """:func:`_align` as the Figure-9 record."""
    lik, post, degenerate = _align(
        layout, cell, goals, weights, goal_index, prior, config, mask, stacklevel=3
    )
    return Explanation(
        cell=cell,
        human_action=human_action,
        goals=goals,
        goal_probs=tuple(weights),
        goal=goals[goal_index],
        likelihoods=tuple(lik),
        prior=tuple(prior),
        posterior=tuple(post),
        action=_argmax4(post),
        degenerate=degenerate,
    )


def explain_step(
    band: Layout | WorldTables,
    cell: Cell | Sequence[int],
    human_action: int | str,
    goals: Sequence[Cell] | Sequence[Sequence[int]],
    prior: ArrayLike,
    config: InferenceConfig | None = None,
    *,
    mask: ArrayLike | None = None,
) -> Explanation:
    """Algorithm 1, lines 4–10, at one state: the whole of Figure 9 as one record.

    Gives bit-for-bit the numbers of :func:`align` on a batch of one, but faster (plain
    Python: a handful of operations on four actions and a few goals).

    Args:
        band: the layout (or its tables).
        cell: the state's cell ``s = (r, θ)``.
        human_action: ``aH`` as a code ``0..3`` or a letter ``L R F B``.
        goals: the goal space ``G`` (its order breaks ties).
        prior: π0(a | s), four non-negative numbers.
        config: β and the mode (default: the paper's rule; ``accumulate`` needs
            :class:`ShortHorizonStep`, which keeps the history).
        mask: extra action mask, ANDed with the band's.

    Raises:
        LayoutError: ``cell`` or a goal is outside the band.
        InvalidActionError: ``human_action`` is not an action or leaves the band.
        ConfigError: a malformed prior, mask or goal space.
    """
    layout = _layout_of(band)
    config = config or _DEFAULT_CONFIG
    here = _cell_tuple(layout, cell, "cell")
    code, reached = _human_next(layout, here, human_action)
    goal_cells = _goal_tuple(layout, goals)
    _, table = _weight_table(config.beta, layout.rings + layout.n_sectors + 1)
    weights, best = _fast_goal_probs(reached, goal_cells, table)
    return _explain(
        layout, here, code, goal_cells, weights, best, _prior_tuple(prior), config, _mask_list(mask)
    )


# --------------------------------------------------------------------------- the SH step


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

    >>> from shared_autonomy.env import FellerBuncherEnv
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
        self.layout = _layout_of(band)
        self.config = config or _DEFAULT_CONFIG
        self._table = _weight_table(
            self.config.beta, self.layout.rings + self.layout.n_sectors + 1
        )[1]
        self._goal: Cell | None = None
        self._human_action = -1
        self._goals: tuple[Cell, ...] = ()
        self._belief: dict[Cell, float] = {}
        self._space_seen: tuple[Cell, ...] | None = None
        self._held: tuple[tuple[Cell, ...], list[float], int] = ((), [], 0)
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
        here = _cell_tuple(self.layout, cell, "cell")
        code, reached = _human_next(self.layout, here, human_action)
        goals = _goal_tuple(self.layout, goal_space)
        evidence, best = _fast_goal_probs(reached, goals, self._table)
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
        here, goals, weights, best = held
        return _explain(
            self.layout,
            here,
            self._human_action,
            goals,
            weights,
            best,
            _prior_tuple(prior),
            self.config,
            _mask_list(mask),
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

        >>> from shared_autonomy.env import load_layout
        >>> sh = ShortHorizonStep(load_layout("paper"))
        >>> _ = sh.open((0, 0), Action.L, [(1, 1), (3, 2)])
        >>> step = sh.aligned((0, 1), [(1, 1), (3, 2)], [0.25, 0.25, 0.25, 0.25])
        >>> step.goal, [round(p, 3) for p in step.posterior]
        ((1, 1), [0.018, 0.018, 0.965, 0.0])
        """
        held = self._held_at(cell, goal_space)
        if held is None:
            return None
        here, goals, weights, best = held
        lik, post, _ = _align(
            self.layout,
            here,
            goals,
            weights,
            best,
            _prior_tuple(prior),
            self.config,
            _mask_list(mask),
            stacklevel=2,
        )
        return StepAlignment(goals[best], lik, post)

    def _held_at(
        self, cell: Cell | Sequence[int], goal_space: Sequence[Cell] | Sequence[Sequence[int]]
    ) -> tuple[Cell, tuple[Cell, ...], list[float], int] | None:
        """``(s, goals held, their weights, index of g*)``, or ``None`` (closing the step)
        when it is closed, ``s`` is ``g*``, or ``g*`` left the goal space."""
        if self._goal is None:
            return None
        here = _cell_tuple(self.layout, cell, "cell")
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
            goals = tuple(_cell_tuple(self.layout, g, "goal_space") for g in goal_space)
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
            self._held = (held, weights, held.index(self._goal))
        return (here, *self._held)

    def _forget_space(self) -> None:
        """Drop the goal space last seen, and what the open step held of it."""
        self._space_seen = None
        self._held = ((), [], 0)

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
