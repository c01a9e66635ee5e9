"""One person's behaviour parameters by maximum likelihood of their recorded answers.

The model is :class:`~shared_autonomy.operators.SimulatedOperator`'s, term for term:

- the person's **goal** at a prompt is the first standing object of their latent order while
  the hand has room, the storage cell when it is full (or nothing stands); their **own**
  action is the first step of their route style (``arc_first``: slew first; else reach first)
  along a shortest path that grabs no other object;
- a **proposal** gets the true opinion +1 when it is the person's own action; −1 when it
  moves away from the goal or grabs another object; otherwise (it approaches) +1 with
  probability ``leniency``. The rating shown is the opinion flipped with ``feedback_noise``;
  an opinion of −1 is overridden with ``override_propensity`` where overriding is allowed,
  and for sure when the same move was proposed from the same cell before in the same plan
  (the loop rule); a +1 is never overridden. The opinion is latent: each answer's
  probability sums over it;
- a **direct action** (in a window the prompt opens) is given with ``direct_rate``; it is a
  uniformly random permissible action with ``mistake_rate``, otherwise Boltzmann-rational:
  ``p(a) ∝ exp(−rationality · cost(a))``, ``cost`` the distance to the goal after ``a``, +2
  for grabbing another object, −0.5 for the person's own route step.

The order and the route are discrete: every order of the ``K`` objects (``K!``, refused for ``K
> 6``) and both routes are tried, the continuous parameters maximised for each (L-BFGS-B with
bounds, :func:`scipy.optimize.minimize`), and the best kept. Goal changes and myopia are not in
the likelihood (the person is taken to keep one order for the whole study). A skipped rating (0)
is missing evidence of the opinion; how often the person skipped is ``skip_rate`` (the operator
skips independently of the opinion and of overriding, so its estimate is the share of unrated
proposals, whatever the hypothesis). A lapse of :data:`LAPSE` is mixed into every proposal's
answer, so that one answer the model rules out (overriding one's own action) costs a hypothesis
dearly without making it impossible.

The data enter only through counts (proposals) and per-window costs (direct actions), so a
hypothesis is scored in a few vectorised operations and equal counts are optimised once.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import minimize

from shared_autonomy.channels import WorldView
from shared_autonomy.env.actions import N_ACTIONS
from shared_autonomy.env.geometry import manhattan, next_cell
from shared_autonomy.env.layout import Cell
from shared_autonomy.errors import ConfigError
from shared_autonomy.operators.simulated import OperatorParams, SimulatedOperator, grabs_other
from shared_autonomy.ppo import single_threaded_blas

from .records import DirectWindow, EpisodeAnswers, ProposalAnswer

MAX_OBJECTS = 6
"""Largest layout whose object orders are enumerated (6! × 2 = 1,440 hypotheses)."""
LAPSE = 1e-3
"""Probability mass of an answer outside the model, spread over the possible answers."""
RATIONALITY_BOUNDS = (0.0, 10.0)
"""Search range of ``rationality``: at 10 a step away is e²⁰ times less likely than one toward."""
TIE = 1e-6
"""Log-likelihoods closer than this count as a tie between hypotheses."""

_OWN, _LENIENT, _AWAY = 0, 1, 2
_RATINGS = (-1, 0, 1)
# Override states of a proposal: not allowed (the last action left), allowed, allowed and
# repeated (the model then overrides a −1 for sure).
_FORBIDDEN, _FREE, _REPEATED = 0, 1, 2
_PER_CLASS = 3 * 2 * 3  # rating × overridden × override state
_CELLS = 3 * _PER_CLASS  # opinion class first
# The lapse's share of each cell: the answers possible in it are two ratings (unless the
# rating was skipped) times two override choices (one where overriding is not allowed).
_LAPSE_SHARE = (
    np.array([0.5, 1.0, 0.5])[None, :, None, None]
    * np.array([[1.0, 0.5, 0.5], [0.0, 0.5, 0.5]])[None, None, :, :]
)


@dataclass(frozen=True)
class FittedPerson:
    """One person's maximum-likelihood parameters (``None``: the data hold no evidence)."""

    name: str
    order: tuple[int, ...]
    """The best object order (object slots of the layout); see :attr:`tied`."""
    arc_first: bool | None
    """Route style; ``None`` when both fit equally well."""
    leniency: float | None
    override_propensity: float | None
    feedback_noise: float | None
    rationality: float | None
    mistake_rate: float | None
    direct_rate: float | None
    skip_rate: float | None
    """Share of proposals left unrated (``None`` without proposals)."""
    log_likelihood: float
    proposals: int
    """Proposal prompts answered."""
    windows: int
    """Direct-action windows opened (used or not)."""
    tied: int
    """Hypotheses (order, route) within :data:`TIE` of the best (1: the best is unique)."""
    hypotheses: int

    def values(self) -> dict[str, float]:
        """The fitted continuous parameters that have evidence, by name."""
        return {n: float(v) for n in FITTED if (v := getattr(self, n)) is not None}


FITTED = (
    "leniency",
    "override_propensity",
    "feedback_noise",
    "rationality",
    "mistake_rate",
    "direct_rate",
    "skip_rate",
)
"""The continuous parameters :func:`fit_person` estimates."""


class _Features:
    """The data, reduced to what each goal × route hypothesis needs."""

    def __init__(self, answers: Sequence[EpisodeAnswers], objects: tuple[Cell, ...]) -> None:
        proposals = [p for e in answers for p in e.proposals]
        windows = [w for e in answers for w in e.windows]
        used = [w for w in windows if w.action is not None]
        self.objects = objects
        self.n_proposals, self.n_windows, self.n_used = len(proposals), len(windows), len(used)
        routes = tuple(SimulatedOperator(OperatorParams(arc_first=arc)) for arc in (True, False))
        goals = len(objects) + 1
        self.p_standing, self.p_storage = _goal_inputs([p.world for p in proposals], objects)
        self.p_class = np.array(
            [
                [[_opinion_class(p, g, r) for r in routes] for g in _goals(p.world, objects)]
                for p in proposals
            ],
            dtype=np.int64,
        ).reshape(len(proposals), goals, 2)
        self.p_rating = np.array(
            [_RATINGS.index(int(np.sign(p.rating))) for p in proposals], dtype=np.int64
        )
        self.p_state = np.array(
            [
                _FORBIDDEN if not p.override_allowed else _REPEATED if p.repeated else _FREE
                for p in proposals
            ],
            dtype=np.int64,
        )
        overridden = np.array([int(p.override) for p in proposals], dtype=np.int64)
        # The answer's cell within its opinion class: rating × overridden × override state.
        self.p_answer = (self.p_rating * 2 + overridden) * 3 + self.p_state
        self.n_skipped = int((self.p_rating == _RATINGS.index(0)).sum())
        self.d_standing, self.d_storage = _goal_inputs([w.world for w in used], objects)
        self.d_cost = np.array(
            [[[_costs(w, g, r) for r in routes] for g in _goals(w.world, objects)] for w in used],
            dtype=np.float64,
        ).reshape(len(used), goals, 2, N_ACTIONS)
        self.d_chosen = np.array([w.action for w in used], dtype=np.int64)
        self.d_permissible = np.array([sum(w.world.mask) for w in used], dtype=np.float64)

    def goal_index(
        self, standing: NDArray[np.bool_], storage: NDArray[np.bool_], rank: NDArray[np.int64]
    ) -> NDArray[np.int64]:
        """Per prompt, the goal (object slot, or ``K`` for storage) of the order ``rank``."""
        k = len(self.objects)
        first = np.where(standing, rank[None, :], k + 1).argmin(axis=1)
        goal: NDArray[np.int64] = np.where(storage, k, first)
        return goal


def _goals(world: WorldView, objects: tuple[Cell, ...]) -> list[Cell]:
    return [*objects, world.storage]


def _goal_inputs(
    worlds: Sequence[WorldView], objects: tuple[Cell, ...]
) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """Per prompt: which objects stand; whether the goal is the storage cell, whatever the order."""
    standing = np.array([[c in w.standing for c in objects] for w in worlds], dtype=bool)
    storage = np.array([w.carried >= w.capacity or not w.standing for w in worlds], dtype=bool)
    return standing.reshape(len(worlds), len(objects)), storage


def _opinion_class(answer: ProposalAnswer, goal: Cell, person: SimulatedOperator) -> int:
    world, action = answer.world, answer.proposal
    if action == person.own_action(world, goal):
        return _OWN
    approaches = manhattan(next_cell(world.cell, action), goal) < manhattan(world.cell, goal)
    if grabs_other(world, action, goal) or not approaches:
        return _AWAY
    return _LENIENT


def _costs(window: DirectWindow, goal: Cell, person: SimulatedOperator) -> list[float]:
    """The Boltzmann costs of the model's direct action; ``inf`` off its options."""
    world = window.world
    options = [a for a in range(N_ACTIONS) if world.mask[a] and a not in window.excluded]
    if not options:
        options = [a for a in range(N_ACTIONS) if world.mask[a]]
    own = person.own_action(world, goal)
    return [
        manhattan(next_cell(world.cell, a), goal)
        + 2.0 * grabs_other(world, a, goal)
        - 0.5 * (a == own)
        if a in options
        else math.inf
        for a in range(N_ACTIONS)
    ]


# --------------------------------------------------------------------------- the likelihoods


_OVERRIDE_PLUS = np.array([[1.0, 1.0, 1.0], [0.0, 0.0, 0.0]])[None, None]
"""P(overridden | opinion +1) per [overridden, override state]: a +1 is never overridden."""


def _answer_probabilities(
    leniency: float, propensity: float, noise: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """P(answer cell) for the 54 cells (opinion class × rating × overridden × override state),
    and its derivatives by (leniency, propensity, noise), shape (3, 54)."""
    plus = np.array([1.0, leniency, 0.0])[:, None, None, None]  # P(opinion +1) per class
    d_plus = np.array([0.0, 1.0, 0.0])[:, None, None, None]
    # rating −1, 0 (missing), +1 given the opinion
    rating_plus = np.array([noise, 1.0, 1.0 - noise])[None, :, None, None]
    rating_minus = np.array([1.0 - noise, 1.0, noise])[None, :, None, None]
    d_rating = np.array([1.0, 0.0, -1.0])[None, :, None, None]
    # [overridden, state]: a −1 is overridden with the propensity, or for sure when repeated
    override_minus = np.array([[1.0, 1.0 - propensity, 0.0], [0.0, propensity, 1.0]])[None, None]
    d_override = np.array([[0.0, -1.0, 0.0], [0.0, 1.0, 0.0]])[None, None]
    when_plus = rating_plus * _OVERRIDE_PLUS
    when_minus = rating_minus * override_minus
    model = plus * when_plus + (1 - plus) * when_minus
    gradient = np.stack(
        [
            d_plus * (when_plus - when_minus),
            (1 - plus) * rating_minus * d_override,
            plus * d_rating * _OVERRIDE_PLUS - (1 - plus) * d_rating * override_minus,
        ]
    )
    p = ((1 - LAPSE) * model + LAPSE * _LAPSE_SHARE).reshape(_CELLS)
    return p, (1 - LAPSE) * gradient.reshape(3, _CELLS)


def _best_of(
    negative: Any, starts: Sequence[Sequence[float]], bounds: Sequence[tuple[float, float]]
) -> tuple[NDArray[np.float64], float]:
    """The best L-BFGS-B optimum from several starts (the likelihoods are not concave)."""
    runs = [
        minimize(negative, np.array(s), jac=True, method="L-BFGS-B", bounds=bounds) for s in starts
    ]
    best = min(runs, key=lambda r: float(r.fun))
    return np.asarray(best.x, dtype=np.float64), -float(best.fun)


def _fit_proposals(counts: NDArray[np.int64]) -> tuple[NDArray[np.float64], float]:
    """Maximise Σ counts · log P over (leniency, override propensity, feedback noise)."""
    if counts.sum() == 0:
        return np.array([np.nan, np.nan, np.nan]), 0.0

    seen = counts > 0  # cells that cannot happen (p = 0) are never observed

    def negative(theta: NDArray[np.float64]) -> tuple[float, NDArray[np.float64]]:
        p, gradient = _answer_probabilities(float(theta[0]), float(theta[1]), float(theta[2]))
        p, gradient, n = p[seen], gradient[:, seen], counts[seen]
        return -float(n @ np.log(p)), -(gradient @ (n / p))

    bounds = [(1e-6, 1 - 1e-6), (1e-6, 1 - 1e-6), (1e-6, 0.5)]
    return _best_of(negative, ([0.5, 0.3, 0.05], [0.15, 0.1, 0.02], [0.85, 0.7, 0.1]), bounds)


def _fit_directs(
    cost: NDArray[np.float64], chosen: NDArray[np.int64], permissible: NDArray[np.float64]
) -> tuple[NDArray[np.float64], float]:
    """Maximise the direct actions' log-likelihood over (rationality, mistake rate)."""
    if len(chosen) == 0:
        return np.array([np.nan, np.nan]), 0.0
    finite = np.isfinite(cost)
    n_options = finite.sum(axis=1)
    lowest = np.where(finite, cost, np.inf).min(axis=1)[:, None]
    shifted = np.where(finite, cost - lowest, 0.0)
    rows = np.arange(len(chosen))
    on_option = finite[rows, chosen]
    chosen_cost = np.where(on_option, shifted[rows, chosen], 0.0)

    def negative(theta: NDArray[np.float64]) -> tuple[float, NDArray[np.float64]]:
        beta, mistake = float(theta[0]), float(theta[1])
        weights = np.where(finite, np.exp(-beta * shifted), 0.0)
        total = weights.sum(axis=1)
        boltzmann = np.exp(-beta * chosen_cost) / total
        mean_cost = (weights * shifted).sum(axis=1) / total
        model = mistake / n_options + (1 - mistake) * boltzmann
        p = (1 - LAPSE) * np.where(on_option, model, 0.0) + LAPSE / permissible
        scale = (1 - LAPSE) * on_option / p
        d_beta = (1 - mistake) * boltzmann * (mean_cost - chosen_cost)
        d_mistake = 1.0 / n_options - boltzmann
        gradient = np.array([(scale * d_beta).sum(), (scale * d_mistake).sum()])
        return -float(np.log(p).sum()), -gradient

    bounds = [RATIONALITY_BOUNDS, (1e-6, 0.5)]
    return _best_of(negative, ([4.0, 0.05], [1.0, 0.2], [9.0, 0.01]), bounds)


def _bernoulli(used: int, total: int) -> tuple[float | None, float]:
    if total == 0:
        return None, 0.0
    rate = used / total
    log_l = sum(n * math.log(p) for n, p in ((used, rate), (total - used, 1 - rate)) if n)
    return rate, log_l


# --------------------------------------------------------------------------- the search


def fit_person(
    name: str, answers: Sequence[EpisodeAnswers], objects: tuple[Cell, ...]
) -> FittedPerson:
    """The maximum-likelihood order, route and parameters of one person (see the module).

    Raises:
        ConfigError: the layout has more than :data:`MAX_OBJECTS` objects.
    """
    k = len(objects)
    if k > MAX_OBJECTS:
        raise ConfigError(
            f"the layout has {k} objects: fitting a person enumerates every object order "
            f"({k}! of them) and is limited to {MAX_OBJECTS} objects; calibrate on a layout "
            f"with at most {MAX_OBJECTS}"
        )
    data = _Features(answers, objects)
    # L-BFGS-B's tiny LAPACK calls: a multi-threaded BLAS on a busy machine makes them 50×
    # slower (threads synchronising), so the search runs with one BLAS thread.
    with single_threaded_blas():
        return _best_hypothesis(name, data, k)


def _best_hypothesis(name: str, data: _Features, k: int) -> FittedPerson:
    direct_rate, window_ll = _bernoulli(data.n_used, data.n_windows)
    skip_rate, skip_ll = _bernoulli(data.n_skipped, data.n_proposals)  # the same for every
    window_ll += skip_ll  # hypothesis: it moves the log-likelihood, not the argmax
    proposal_cache: dict[bytes, tuple[NDArray[np.float64], float]] = {}
    direct_cache: dict[bytes, tuple[NDArray[np.float64], float]] = {}
    scored: list[tuple[float, tuple[int, ...], bool, NDArray[np.float64], NDArray[np.float64]]] = []
    p_rows, d_rows = np.arange(data.n_proposals), np.arange(data.n_used)
    for order in itertools.permutations(range(k)):
        rank = np.empty(k, dtype=np.int64)
        rank[list(order)] = np.arange(k)
        p_goal = data.goal_index(data.p_standing, data.p_storage, rank)
        d_goal = data.goal_index(data.d_standing, data.d_storage, rank)
        for route, arc_first in enumerate((True, False)):
            cells = data.p_class[p_rows, p_goal, route] * _PER_CLASS + data.p_answer
            counts = np.bincount(cells, minlength=_CELLS).astype(np.int64)
            key = counts.tobytes()
            if key not in proposal_cache:
                proposal_cache[key] = _fit_proposals(counts)
            cost = data.d_cost[d_rows, d_goal, route]
            d_key = cost.tobytes()
            if d_key not in direct_cache:
                direct_cache[d_key] = _fit_directs(cost, data.d_chosen, data.d_permissible)
            (p_theta, p_ll), (d_theta, d_ll) = proposal_cache[key], direct_cache[d_key]
            scored.append((p_ll + d_ll + window_ll, order, arc_first, p_theta, d_theta))
    best = max(scored, key=lambda s: s[0])
    log_l, order, arc_first, p_theta, d_theta = best
    tied = [s for s in scored if s[0] >= log_l - TIE]
    other_route = max(s[0] for s in scored if s[2] != arc_first)
    rank = np.empty(k, dtype=np.int64)
    rank[list(order)] = np.arange(k)
    classes = data.p_class[
        p_rows, data.goal_index(data.p_standing, data.p_storage, rank), int(not arc_first)
    ]
    evidence = _evidence(classes, data)
    return FittedPerson(
        name=name,
        order=tuple(int(o) for o in order),
        arc_first=None if other_route >= log_l - TIE else arc_first,
        leniency=float(p_theta[0]) if evidence["leniency"] else None,
        override_propensity=float(p_theta[1]) if evidence["override_propensity"] else None,
        feedback_noise=float(p_theta[2]) if evidence["feedback_noise"] else None,
        rationality=float(d_theta[0]) if data.n_used else None,
        mistake_rate=float(d_theta[1]) if data.n_used else None,
        direct_rate=direct_rate,
        skip_rate=skip_rate,
        log_likelihood=float(log_l),
        proposals=data.n_proposals,
        windows=data.n_windows,
        tied=len(tied),
        hypotheses=len(scored),
    )


def _evidence(classes: NDArray[np.int64], data: _Features) -> dict[str, bool]:
    """Which proposal parameters the best hypothesis's answers say anything about."""
    rated = data.p_rating != _RATINGS.index(0)
    free = data.p_state == _FREE
    informative = rated | (data.p_state != _FORBIDDEN)
    return {
        "leniency": bool((informative & (classes == _LENIENT)).any()),
        "override_propensity": bool((free & (classes != _OWN)).any()),
        "feedback_noise": bool(rated.any()),
    }
