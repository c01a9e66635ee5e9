"""Goal inference and the aligned posterior at one state, in plain Python (paper Eqs. 1–3).

The per-decision path: a handful of operations on four actions and a few goals, several times
faster than the numpy path on a batch of one, and bit-for-bit equal to it (both read the
weights of :mod:`shared_autonomy.inference.weights` and add in the same order; a property test
holds them together). Inputs are checked by :mod:`shared_autonomy.inference.checks`.

>>> from shared_autonomy.env import load_layout
>>> step = explain_step(load_layout("paper"), (0, 0), "L", [(1, 1), (1, 0), (1, 4)],
...                     prior=[0.142, 0.673, 0.087, 0.098])
>>> step.goal, step.action
((1, 1), 0)
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import NamedTuple

from numpy.typing import ArrayLike

from shared_autonomy.env.geometry import manhattan
from shared_autonomy.env.layout import Cell, Layout
from shared_autonomy.env.world import WorldTables
from shared_autonomy.inference.checks import (
    cell_tuple,
    goal_tuple,
    human_next,
    layout_of,
    mask_list,
    prior_list,
)
from shared_autonomy.inference.config import (
    DEFAULT_CONFIG,
    DegeneratePosteriorWarning,
    InferenceConfig,
)
from shared_autonomy.inference.explanation import Explanation
from shared_autonomy.inference.weights import FAR, weight_table


class Evidence(NamedTuple):
    """What a direct human action says about the goals, as the one-state path holds it."""

    goals: tuple[Cell, ...]
    """The goal space ``G`` (its order breaks ties)."""
    weights: list[float]
    """``p(g | aH, s)`` (Eq. 2) or ``p(g | history)``, one per goal."""
    goal: int
    """Index of ``g*`` into :attr:`goals`."""


def table_for(layout: Layout, beta: float) -> list[float]:
    """The weights ``exp(β · k)`` for every distance on ``layout``'s band, as a list."""
    return weight_table(beta, layout.rings + layout.n_sectors + 1)[1]


def goal_probs_one(
    cell: Cell, goals: Sequence[Cell], table: list[float]
) -> tuple[list[float], int]:
    """Eq. 2 for one state (``cell`` is ``s ⊕ aH``) and the index of its first maximum."""
    distance = [manhattan(cell, g) for g in goals]
    nearest = min(distance)
    weights = [table[d - nearest] for d in distance]
    total = 0.0
    for w in weights:
        total += w
    probs = [w / total for w in weights]
    return probs, probs.index(max(probs))


def likelihoods_one(
    layout: Layout, cell: Cell, goal: Cell, table: list[float], mask: Sequence[bool] | None
) -> list[float]:
    """Eq. 3 for one state and one goal (unrolled over L, R, F, B: the per-decision path).

    Each ``d_*`` is ``geometry.manhattan(geometry.next_cell(s, a), g*)`` written out: eight
    calls would cost more than the rest of this function, which runs at every decision.
    """
    r, t = cell
    gr, gt = goal
    lo, hi = layout.sectors
    far = FAR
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


def mix_one(goal_weights: Sequence[float], per_goal: Sequence[Sequence[float]]) -> list[float]:
    """``Σ_g w(g) · p(g | a, s)`` for one state, added goal by goal (as the numpy path)."""
    mixed = [0.0, 0.0, 0.0, 0.0]
    first = True
    for w, lik in zip(goal_weights, per_goal, strict=True):
        if first:
            mixed = [w * x for x in lik]
            first = False
        else:
            mixed = [m + w * x for m, x in zip(mixed, lik, strict=True)]
    return mixed


def posterior_one(prior: Sequence[float], lik: Sequence[float]) -> tuple[list[float], bool]:
    """Eq. 1 for one state; the flag says there was no posterior mass, and the likelihood
    (renormalised, on permissible actions only) was returned instead (the prior, where the
    likelihood has no mass either)."""
    j_l, j_r, j_f, j_b = prior[0] * lik[0], prior[1] * lik[1], prior[2] * lik[2], prior[3] * lik[3]
    total = j_l + j_r + j_f + j_b
    if total > 0:
        return [j_l / total, j_r / total, j_f / total, j_b / total], False
    norm = lik[0] + lik[1] + lik[2] + lik[3]
    if norm > 0:
        return [lik[0] / norm, lik[1] / norm, lik[2] / norm, lik[3] / norm], True
    return list(prior), True  # no evidence either: the prior as it is


def argmax4(values: Sequence[float]) -> int:
    """The first action code with the highest value (the tie rule of the numpy path)."""
    best = 0
    for a in (1, 2, 3):
        if values[a] > values[best]:
            best = a
    return best


def align_one(
    layout: Layout,
    cell: Cell,
    evidence: Evidence,
    prior: list[float],
    config: InferenceConfig,
    table: list[float],
    mask: list[bool] | None,
    stacklevel: int,
) -> tuple[list[float], list[float], bool]:
    """Eqs. 3 and 1 at ``cell`` given the evidence (all validated) and the weights of
    ``config.beta`` (:func:`table_for`): ``(likelihoods, posterior, degenerate)``. A
    degenerate posterior warns at the frame ``stacklevel`` levels above the caller of this
    function (1: that caller)."""
    if config.mode == "argmax":
        lik = likelihoods_one(layout, cell, evidence.goals[evidence.goal], table, mask)
    else:
        per_goal = [likelihoods_one(layout, cell, g, table, mask) for g in evidence.goals]
        lik = mix_one(evidence.weights, per_goal)
    post, degenerate = posterior_one(prior, lik)
    if degenerate:
        warnings.warn(
            DegeneratePosteriorWarning(
                f"at cell {list(cell)} no permissible action has posterior mass (the prior "
                f"{prior} sits on actions the likelihood rules out): returned the likelihood"
            ),
            stacklevel=stacklevel + 1,
        )
    return lik, post, degenerate


def explain_one(
    layout: Layout,
    cell: Cell,
    human_action: int,
    evidence: Evidence,
    prior: list[float],
    config: InferenceConfig,
    table: list[float],
    mask: list[bool] | None,
) -> Explanation:
    """:func:`align_one` as the Figure-9 record."""
    lik, post, degenerate = align_one(
        layout, cell, evidence, prior, config, table, mask, stacklevel=3
    )
    return Explanation(
        cell=cell,
        human_action=human_action,
        goals=evidence.goals,
        goal_probs=tuple(evidence.weights),
        goal=evidence.goals[evidence.goal],
        likelihoods=tuple(lik),
        prior=tuple(prior),
        posterior=tuple(post),
        action=argmax4(post),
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

    Gives bit-for-bit the numbers of :func:`~shared_autonomy.inference.align` on a batch of
    one, but faster (plain Python: a handful of operations on four actions and a few goals).

    Args:
        band: the layout (or its tables).
        cell: the state's cell ``s = (r, θ)``.
        human_action: ``aH`` as a code ``0..3`` or a letter ``L R F B``.
        goals: the goal space ``G`` (its order breaks ties).
        prior: π0(a | s), four non-negative numbers.
        config: β and the mode (default: the paper's rule; ``accumulate`` needs
            :class:`~shared_autonomy.inference.ShortHorizonStep`, which keeps the history).
        mask: extra action mask, ANDed with the band's.

    Raises:
        LayoutError: ``cell`` or a goal is outside the band.
        InvalidActionError: ``human_action`` is not an action or leaves the band.
        ConfigError: a malformed prior, mask or goal space.
    """
    layout = layout_of(band)
    config = config or DEFAULT_CONFIG
    here = cell_tuple(layout, cell, "cell")
    code, reached = human_next(layout, here, human_action)
    goal_cells = goal_tuple(layout, goals)
    table = table_for(layout, config.beta)
    weights, best = goal_probs_one(reached, goal_cells, table)
    evidence = Evidence(goal_cells, weights, best)
    return explain_one(
        layout, here, code, evidence, prior_list(prior), config, table, mask_list(mask)
    )
