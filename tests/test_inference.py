"""Block VII: goal inference (Eq. 2), likelihoods (Eq. 3), posterior (Eq. 1) and the SH step.

The hand-computed cases use that a one-cell move changes the Manhattan distance to a goal by
exactly ±1: with β = −2 an approaching action weighs 1 and a departing one ``q = e^{−4}``
(relative to the nearest successor), so every likelihood is a ratio of 1s and qs.
"""

from __future__ import annotations

import inspect
import math
from typing import NamedTuple

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from shared_autonomy.env import Action, FellerBuncherEnv, Layout, load_layout
from shared_autonomy.errors import ConfigError, InvalidActionError, LayoutError
from shared_autonomy.inference import (
    CloseReason,
    DegeneratePosteriorWarning,
    InferenceConfig,
    ShortHorizonStep,
    action_masks,
    align,
    explain_step,
    goal_likelihoods,
    goal_probabilities,
    infer_goal,
    likelihoods,
    manhattan,
    mix_likelihoods,
    posterior,
    successor,
    update_goal_belief,
)

PAPER = load_layout("paper")
PAPER_G = [(1, 1), (1, 0), (1, 4)]
PAPER_PRIOR = [0.142, 0.673, 0.087, 0.098]
Q = math.exp(-4.0)  # weight of a departing move relative to an approaching one, β = −2


# --------------------------------------------------------------------------- §7.1


def test_paper_section_7_1_worked_example() -> None:
    step = explain_step(PAPER, (0, 0), Action.L, PAPER_G, PAPER_PRIOR)
    assert step.goal == (1, 1)
    assert [round(p, 3) for p in step.likelihoods] == [0.495, 0.009, 0.495, 0.0]
    assert step.likelihoods[3] == 0.0
    np.testing.assert_allclose(step.posterior, [0.589, 0.051, 0.36, 0.0], atol=0.002)
    assert step.posterior[3] == 0.0
    assert step.action == Action.L
    # exact values: L and F approach [1, 1], R departs, B leaves the band
    np.testing.assert_allclose(step.likelihoods, [1 / (2 + Q), Q / (2 + Q), 1 / (2 + Q), 0])


def test_paper_example_goal_probabilities_by_hand() -> None:
    # s ⊕ aH = [0, 1]: distances 1, 2, 4 to [1, 1], [1, 0], [1, 4]
    z = math.exp(-2) + math.exp(-4) + math.exp(-8)
    expected = [math.exp(-2) / z, math.exp(-4) / z, math.exp(-8) / z]
    np.testing.assert_allclose(goal_probabilities((0, 1), PAPER_G), expected, rtol=1e-12)
    np.testing.assert_allclose(expected, [0.878878, 0.118943, 0.002179], atol=1e-6)
    step = explain_step(PAPER, (0, 0), "L", PAPER_G, PAPER_PRIOR)
    np.testing.assert_allclose(step.goal_probs, expected, rtol=1e-12)


# --------------------------------------------------------------------------- hand cases


def test_goal_tie_goes_to_the_first_goal_in_the_given_order() -> None:
    # aH = F from [0, 0] reaches [1, 0]: [1, 1] and [1, -1] are both one cell away
    forward = explain_step(PAPER, (0, 0), "F", [(1, 1), (1, -1)], [0.25] * 4)
    backward = explain_step(PAPER, (0, 0), "F", [(1, -1), (1, 1)], [0.25] * 4)
    assert forward.goal_probs == (0.5, 0.5) == backward.goal_probs
    assert forward.goal == (1, 1)
    assert backward.goal == (1, -1)
    assert infer_goal([0.3, 0.35, 0.35]).tolist() == 1


def test_masked_actions_at_a_corner() -> None:
    # [0, -3]: R (θ−1) and B (r−1) leave the band; goal [2, -3]: L departs (d 3), F approaches (d 1)
    lik = likelihoods(PAPER, (0, -3), (2, -3))
    np.testing.assert_allclose(lik, [Q / (1 + Q), 0.0, 1 / (1 + Q), 0.0], rtol=1e-12)
    assert lik[1] == 0.0 and lik[3] == 0.0
    post = posterior([0.25, 0.25, 0.25, 0.25], lik)
    np.testing.assert_allclose(post, [0.017986, 0.0, 0.982014, 0.0], atol=1e-6)
    assert post[1] == 0.0 and post[3] == 0.0


def test_extra_mask_renormalises_over_the_remaining_actions() -> None:
    # at [1, 0] toward [3, 2]: L, F approach; masking F leaves L against the departing R, B
    lik = likelihoods(PAPER, (1, 0), (3, 2), mask=[True, True, False, True])
    np.testing.assert_allclose(lik, [1 / (1 + 2 * Q), Q / (1 + 2 * Q), 0.0, Q / (1 + 2 * Q)])
    assert lik[2] == 0.0


def test_posterior_tie_goes_to_the_first_action() -> None:
    # at [1, 0] toward [3, 2]: L and F approach (d 3), R and B depart (d 5)
    step = explain_step(PAPER, (1, 0), "F", [(3, 2)], [0.4, 0.1, 0.4, 0.1])
    np.testing.assert_allclose(step.likelihoods, np.array([1, Q, 1, Q]) / (2 + 2 * Q))
    total = 0.8 + 0.2 * Q
    np.testing.assert_allclose(step.posterior, [0.4 / total, 0.1 * Q / total] * 2)
    np.testing.assert_allclose(step.posterior[:2], [0.497721, 0.002279], atol=1e-6)
    assert step.posterior[0] == step.posterior[2]
    assert step.action == Action.L


def test_at_the_goal_every_move_departs_equally() -> None:
    lik = likelihoods(PAPER, (1, 0), (1, 0))
    assert lik.tolist() == [0.25, 0.25, 0.25, 0.25]
    np.testing.assert_allclose(posterior(PAPER_PRIOR, lik), PAPER_PRIOR)


def test_beta_zero_returns_the_prior_on_permissible_actions() -> None:
    step = explain_step(PAPER, (0, 0), "L", PAPER_G, PAPER_PRIOR, InferenceConfig(beta=0.0))
    assert step.goal_probs == (1 / 3, 1 / 3, 1 / 3)
    assert step.goal == (1, 1)  # all tied: the first goal
    np.testing.assert_allclose(step.likelihoods, [1 / 3, 1 / 3, 1 / 3, 0.0])
    np.testing.assert_allclose(step.posterior, [0.142 / 0.902, 0.673 / 0.902, 0.087 / 0.902, 0])


def test_degenerate_posterior_returns_the_prior_with_a_warning() -> None:
    # all prior mass on B, which leaves the band at [0, 0]
    with pytest.warns(DegeneratePosteriorWarning, match="returned the prior"):
        step = explain_step(PAPER, (0, 0), "L", PAPER_G, [0.0, 0.0, 0.0, 1.0])
    assert step.posterior == (0.0, 0.0, 0.0, 1.0)
    assert step.degenerate
    # The warning points at the line that made the call, on every path.
    sh = ShortHorizonStep(PAPER)
    sh.open((0, 1), "R", PAPER_G)
    on_b = [0.0, 0.0, 0.0, 1.0]
    with pytest.warns(DegeneratePosteriorWarning) as caught:
        line = inspect.currentframe().f_lineno + 1  # type: ignore[union-attr]
        explain_step(PAPER, (0, 0), "L", PAPER_G, on_b)
        sh.posterior_at((0, 0), PAPER_G, on_b)
        sh.aligned((0, 0), PAPER_G, on_b)
    assert [(w.filename, w.lineno) for w in caught] == [(__file__, line + k) for k in range(3)]
    with pytest.warns(DegeneratePosteriorWarning):
        post = posterior([[0.0, 0.0, 0.0, 1.0], PAPER_PRIOR], likelihoods(PAPER, (0, 0), (1, 1)))
    assert post[0].tolist() == [0.0, 0.0, 0.0, 1.0]
    assert np.isfinite(post).all()
    np.testing.assert_allclose(post[1].sum(), 1.0)


def test_marginal_mode_by_hand() -> None:
    z = math.exp(-2) + math.exp(-4) + math.exp(-8)
    weights = np.array([math.exp(-2), math.exp(-4), math.exp(-8)]) / z
    per_goal = np.array(
        [
            [1, Q, 1, 0],  # [1, 1]: L, F approach
            [Q, Q, 1, 0],  # [1, 0]: only F approaches
            [1, Q, 1, 0],  # [1, 4]: L, F approach
        ]
    )
    per_goal = per_goal / per_goal.sum(axis=1, keepdims=True)
    mixed = weights @ per_goal
    expected = np.array(PAPER_PRIOR) * mixed
    expected /= expected.sum()
    config = InferenceConfig(mode="marginal")
    step = explain_step(PAPER, (0, 0), "L", PAPER_G, PAPER_PRIOR, config)
    np.testing.assert_allclose(step.likelihoods, mixed, rtol=1e-12)
    np.testing.assert_allclose(step.posterior, expected, rtol=1e-12)
    np.testing.assert_allclose(goal_likelihoods(PAPER, (0, 0), PAPER_G), per_goal, rtol=1e-12)
    assert step.action == Action.L


def test_recursive_bayes_by_hand() -> None:
    first = [0.8, 0.2]
    second = [0.3, 0.7]
    # hazard 0: plain product
    np.testing.assert_allclose(
        update_goal_belief(first, second, hazard=0.0), [0.24 / 0.38, 0.14 / 0.38]
    )
    # hazard 0.5: predicted = 0.5 · [0.8, 0.2] + 0.5 · [0.5, 0.5] = [0.65, 0.35]
    predicted = np.array([0.65, 0.35]) * second
    np.testing.assert_allclose(
        update_goal_belief(first, second, hazard=0.5), predicted / predicted.sum()
    )
    # hazard 1 forgets the history: Eq. 2 of the latest action alone
    np.testing.assert_allclose(update_goal_belief(first, second, hazard=1.0), second)
    # a goal that left the space: the rest is renormalised; nothing left → uniform
    np.testing.assert_allclose(
        update_goal_belief([0.5, 0.5, 0.0], [0.2, 0.3, 0.5], 0.0, goal_mask=[False, True, True]),
        [0.0, 1.0, 0.0],
    )
    np.testing.assert_allclose(
        update_goal_belief([1.0, 0.0], [0.25, 0.75], 0.0, goal_mask=[False, True]), [0.0, 1.0]
    )


def test_helpers() -> None:
    assert manhattan((0, 0), (2, -3)).tolist() == 5
    assert successor(PAPER, (0, 0), 2).tolist() == [1, 0]
    assert action_masks(PAPER, [(0, 6), (3, -3)]).tolist() == [
        [False, True, True, False],
        [True, False, False, True],
    ]
    np.testing.assert_allclose(
        mix_likelihoods([1.0, 0.0], [[0.5, 0.5, 0, 0], [0, 0, 1, 0]]),
        [
            0.5,
            0.5,
            0.0,
            0.0,
        ],
    )


# --------------------------------------------------------------------------- errors


def test_errors_name_the_argument() -> None:
    with pytest.raises(LayoutError, match=r"cell = \[4, 0\] is outside the band"):
        explain_step(PAPER, (4, 0), "L", PAPER_G, PAPER_PRIOR)
    with pytest.raises(InvalidActionError, match="human action B is impermissible at cell"):
        explain_step(PAPER, (0, 0), "B", PAPER_G, PAPER_PRIOR)
    with pytest.raises(InvalidActionError, match="not one of L, R, F, B"):
        explain_step(PAPER, (0, 0), "X", PAPER_G, PAPER_PRIOR)
    with pytest.raises(ConfigError, match="prior has 3 entries"):
        explain_step(PAPER, (0, 0), "L", PAPER_G, [0.5, 0.25, 0.25])
    with pytest.raises(ConfigError, match="non-negative"):
        explain_step(PAPER, (0, 0), "L", PAPER_G, [1.5, -0.5, 0.0, 0.0])
    with pytest.raises(LayoutError, match=r"goals\[1\] = \[1, 9\]"):
        explain_step(PAPER, (0, 0), "L", [(1, 1), (1, 9)], PAPER_PRIOR)
    with pytest.raises(ConfigError, match="goals is empty"):
        explain_step(PAPER, (0, 0), "L", [], PAPER_PRIOR)
    with pytest.raises(ConfigError, match="twice"):
        explain_step(PAPER, (0, 0), "L", [(1, 1), (1, 1)], PAPER_PRIOR)
    with pytest.raises(InvalidActionError, match="impermissible at cell"):
        align(PAPER, [(0, 0), (0, 6)], [0, 0], PAPER_G, PAPER_PRIOR)
    with pytest.raises(LayoutError, match=r"cells\[1\]"):
        likelihoods(PAPER, [(0, 0), (0, 7)], (1, 1))
    with pytest.raises(ConfigError, match="goal space of state"):
        align(PAPER, [(0, 0)], [0], PAPER_G, PAPER_PRIOR, goal_mask=[[False, False, False]])


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"beta": 1.0}, "beta = 1.0 must be <= 0"),
        ({"beta": float("nan")}, "finite"),
        ({"mode": "mean"}, "mode = 'mean'"),
        ({"hazard": 1.5}, "hazard = 1.5"),
    ],
)
def test_config_validation(kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        InferenceConfig(**kwargs)  # type: ignore[arg-type]


# --------------------------------------------------------------------------- properties


@st.composite
def layouts(draw: st.DrawFn) -> Layout:
    rings = draw(st.integers(1, 5))
    lo = draw(st.integers(-6, 3))
    n_sectors = draw(st.integers(1 if rings > 2 else 3, 9))
    cells = [(r, lo + k) for r in range(rings) for k in range(n_sectors)]
    picked = draw(st.permutations(cells))
    n_objects = draw(st.integers(1, min(4, len(cells) - 2)))
    return Layout(
        name="random",
        rings=rings,
        sectors=(lo, lo + n_sectors - 1),
        start=picked[0],
        storage=picked[1],
        objects=tuple(picked[2 : 2 + n_objects]),
    )


class Case(NamedTuple):
    layout: Layout
    cell: tuple[int, int]
    human: int
    goals: list[tuple[int, int]]
    prior: np.ndarray
    beta: float


@st.composite
def situations(draw: st.DrawFn, max_goals: int = 6) -> Case:
    layout = draw(layouts())
    lo, hi = layout.sectors
    cells = [(r, t) for r in range(layout.rings) for t in range(lo, hi + 1)]
    cell = draw(st.sampled_from(cells))
    human = draw(st.sampled_from(np.flatnonzero(action_masks(layout, cell)).tolist()))
    goals = draw(st.lists(st.sampled_from(cells), min_size=1, max_size=max_goals, unique=True))
    prior = np.array(draw(st.lists(st.floats(0.01, 1.0), min_size=4, max_size=4)))
    beta = draw(st.sampled_from([-2.0, -0.5, -5.0, -30.0]))
    return Case(layout, cell, human, goals, prior / prior.sum(), beta)


PROPERTY = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
MODES = st.sampled_from(["argmax", "marginal"])


@PROPERTY
@given(situations(), MODES)
def test_posterior_is_a_distribution_on_permissible_actions(case: Case, mode: str) -> None:
    config = InferenceConfig(beta=case.beta, mode=mode)  # type: ignore[arg-type]
    step = explain_step(case.layout, case.cell, case.human, case.goals, case.prior, config)
    mask = action_masks(case.layout, case.cell)
    post = np.array(step.posterior)
    assert math.isclose(post.sum(), 1.0, rel_tol=1e-12)
    assert (post[~mask] == 0).all()
    assert (np.array(step.likelihoods)[~mask] == 0).all()
    assert math.isclose(sum(step.likelihoods), 1.0, rel_tol=1e-12)
    assert math.isclose(sum(step.goal_probs), 1.0, rel_tol=1e-12)
    assert mask[step.action]


@PROPERTY
@given(situations(max_goals=12), MODES, st.lists(st.booleans(), min_size=4, max_size=4))
def test_fast_single_state_path_agrees_bit_for_bit_with_numpy(
    case: Case, mode: str, extra: list[bool]
) -> None:
    config = InferenceConfig(beta=case.beta, mode=mode)  # type: ignore[arg-type]
    band = action_masks(case.layout, case.cell)
    assume((band & np.array(extra)).any())
    fast = explain_step(
        case.layout, case.cell, case.human, case.goals, case.prior, config, mask=extra
    )
    batch = align(
        case.layout, [case.cell], [case.human], case.goals, [case.prior], config, mask=[extra]
    )
    assert fast.goal_probs == tuple(batch.goal_probs[0].tolist())
    assert fast.goal == case.goals[int(batch.goal[0])]
    assert fast.likelihoods == tuple(batch.likelihoods[0].tolist())
    assert fast.posterior == tuple(batch.posterior[0].tolist())
    assert fast.action == int(batch.action[0])


@PROPERTY
@given(situations())
def test_beta_to_zero_gives_the_prior(case: Case) -> None:
    mask = action_masks(case.layout, case.cell)
    prior = np.where(mask, case.prior, 0.0)
    prior /= prior.sum()
    for beta, tolerance in ((0.0, 1e-12), (-1e-9, 1e-8)):
        config = InferenceConfig(beta=beta)
        step = explain_step(case.layout, case.cell, case.human, case.goals, prior, config)
        np.testing.assert_allclose(step.posterior, prior, rtol=tolerance, atol=1e-15)


@PROPERTY
@given(situations(max_goals=1))
def test_one_goal_makes_the_posterior_favour_approaching_actions(case: Case) -> None:
    cell, goal = case.cell, case.goals[0]
    assume(cell != goal)
    mask = action_masks(case.layout, cell)
    reached = np.array(cell) + np.array([a.delta for a in Action])
    closer = (np.abs(reached - np.array(goal)).sum(axis=1) < manhattan(cell, goal)) & mask
    farther = ~closer & mask
    config = InferenceConfig(beta=case.beta)
    step = explain_step(case.layout, cell, case.human, [goal], case.prior, config)
    post = np.array(step.posterior)
    assert closer.any()  # the band is connected: some move always approaches
    if farther.any():
        ratio = post / case.prior
        assert ratio[closer].min() > ratio[farther].max()
        share_prior = case.prior[closer].sum() / case.prior[mask].sum()
        assert post[closer].sum() > share_prior
    uniform = explain_step(case.layout, cell, case.human, [goal], [0.25] * 4)
    assert closer[uniform.action]


@PROPERTY
@given(situations())
def test_goal_inference_picks_the_first_nearest_goal(case: Case) -> None:
    reached = successor(case.layout, case.cell, case.human)
    distance = manhattan(reached, case.goals)
    probs = goal_probabilities(reached, case.goals, case.beta)
    assert int(infer_goal(probs)) == int(np.argmin(distance))
    assert np.all(np.diff(probs[np.argsort(distance, kind="stable")]) <= 0)
    np.testing.assert_allclose(probs.sum(), 1.0)


@settings(max_examples=60, deadline=None)
@given(situations(max_goals=12), st.integers(2, 6), MODES)
def test_batched_align_equals_one_state_at_a_time(case: Case, n: int, mode: str) -> None:
    layout = case.layout
    rng = np.random.default_rng(n)
    cells = np.stack(
        [
            rng.integers(0, layout.rings, n),
            rng.integers(layout.sectors[0], layout.sectors[1] + 1, n),
        ],
        axis=1,
    )
    humans = (action_masks(layout, cells) * rng.random((n, 4))).argmax(axis=1)
    goals = np.array(case.goals)
    goal_mask = rng.random((n, len(goals))) < 0.7
    goal_mask[:, 0] = True
    priors = rng.dirichlet(np.ones(4), size=n)
    config = InferenceConfig(beta=case.beta, mode=mode)  # type: ignore[arg-type]
    batch = align(layout, cells, humans, goals, priors, config, goal_mask=goal_mask)
    for i in range(n):
        members = [g for g, m in zip(case.goals, goal_mask[i], strict=True) if m]
        cell = (int(cells[i, 0]), int(cells[i, 1]))
        one = explain_step(layout, cell, int(humans[i]), members, priors[i], config)
        assert one.goal == case.goals[int(batch.goal[i])]
        assert one.posterior == tuple(batch.posterior[i].tolist())
        assert int(batch.action[i]) == one.action


# --------------------------------------------------------------------------- SH step


def test_sh_step_opens_holds_and_closes_on_reaching_g_star() -> None:
    sh = ShortHorizonStep(PAPER)
    assert not sh.is_open
    assert sh.posterior_at((0, 0), PAPER_G, PAPER_PRIOR) is None
    assert sh.open((0, 0), "L", PAPER_G) == (1, 1)
    assert sh.is_open and sh.goal == (1, 1) and sh.opened_at == (0, 0)
    first = sh.posterior_at((0, 0), PAPER_G, PAPER_PRIOR, [True, True, True, False])
    assert first is not None
    assert first.posterior == explain_step(PAPER, (0, 0), "L", PAPER_G, PAPER_PRIOR).posterior
    # hold: at [1, -1] the nearest goal is [1, 0], but the evidence stays [1, 1]
    held = sh.posterior_at((1, -1), PAPER_G, [0.25] * 4)
    assert held is not None and held.goal == (1, 1)
    np.testing.assert_allclose(held.likelihoods, np.array([1, Q, Q, Q]) / (1 + 3 * Q))
    assert held.action == Action.L
    assert sh.posterior_at((1, 1), PAPER_G, PAPER_PRIOR) is None
    assert not sh.is_open and sh.close_reason is CloseReason.GOAL_REACHED


def test_sh_step_closes_when_g_star_leaves_the_goal_space() -> None:
    sh = ShortHorizonStep(PAPER)
    sh.open((0, 0), "L", PAPER_G)
    assert sh.posterior_at((0, 1), [(1, 0), (1, 4)], PAPER_PRIOR) is None
    assert sh.close_reason is CloseReason.GOAL_LEFT


def test_sh_step_closes_at_the_next_direct_action_and_reopens() -> None:
    sh = ShortHorizonStep(PAPER)
    sh.open((0, 0), "L", PAPER_G)
    assert sh.open((0, 2), "L", PAPER_G) == (1, 4)  # [0, 3]: 2 from [1, 4], 3 from [1, 1]
    assert sh.close_reason is CloseReason.DIRECT_ACTION
    assert sh.is_open and sh.goal == (1, 4) and sh.opened_at == (0, 2)


def test_sh_step_marginal_drops_goals_that_left_and_renormalises() -> None:
    config = InferenceConfig(mode="marginal")
    sh = ShortHorizonStep(PAPER, config)
    sh.open((0, 0), "L", PAPER_G)
    step = sh.posterior_at((0, 2), [(1, 1), (1, 4)], PAPER_PRIOR)
    assert step is not None
    belief = sh.belief
    total = belief[(1, 1)] + belief[(1, 4)]
    np.testing.assert_allclose(step.goal_probs, [belief[(1, 1)] / total, belief[(1, 4)] / total])
    assert step.goals == ((1, 1), (1, 4))
    mixed = mix_likelihoods(step.goal_probs, goal_likelihoods(PAPER, (0, 2), [(1, 1), (1, 4)]))
    np.testing.assert_allclose(step.likelihoods, mixed, rtol=1e-12)
    np.testing.assert_allclose(step.posterior, posterior(PAPER_PRIOR, mixed), rtol=1e-12)


def test_sh_step_accumulates_evidence_across_direct_actions() -> None:
    config = InferenceConfig(accumulate=True, hazard=0.0)
    sh = ShortHorizonStep(PAPER, config)
    sh.open((0, 0), "L", PAPER_G)
    first = np.array([sh.belief[g] for g in PAPER_G])
    sh.open((0, 3), "R", PAPER_G)  # to [0, 2]
    second = goal_probabilities((0, 2), PAPER_G)
    expected = first * second / (first * second).sum()
    np.testing.assert_allclose([sh.belief[g] for g in PAPER_G], expected, rtol=1e-12)
    # hazard 1 forgets: the belief is the latest action's Eq. 2
    forget = ShortHorizonStep(PAPER, InferenceConfig(accumulate=True, hazard=1.0))
    forget.open((0, 0), "L", PAPER_G)
    forget.open((0, 3), "L", PAPER_G)
    np.testing.assert_allclose(
        [forget.belief[g] for g in PAPER_G], goal_probabilities((0, 4), PAPER_G), rtol=1e-12
    )
    # without accumulate the history is never used
    plain = ShortHorizonStep(PAPER)
    plain.open((0, 0), "L", PAPER_G)
    plain.open((0, 3), "L", PAPER_G)
    assert [plain.belief[g] for g in PAPER_G] == goal_probabilities((0, 4), PAPER_G).tolist()
    sh.reset()
    assert sh.belief == {} and not sh.is_open and sh.close_reason is None


def test_sh_step_accumulated_evidence_can_overrule_the_latest_action() -> None:
    # Three L presses toward [1, 4], then an R that alone points at [1, 2]: with the history
    # (factors 1 : 1, 1 : e^-4, 1 : e^-4, then e^-4 : 1) [1, 4] stays g*.
    goals = [(1, 4), (1, 2)]
    sh = ShortHorizonStep(PAPER, InferenceConfig(accumulate=True, hazard=0.0))
    sh.open((0, 2), "L", goals)  # to [0, 3]: 2 from [1, 4], 2 from [1, 2]
    sh.open((0, 3), "L", goals)  # to [0, 4]: 1 vs 3
    sh.open((0, 4), "L", goals)  # to [0, 5]: 2 vs 4
    assert sh.open((0, 2), "R", goals) == (1, 4)  # to [0, 1]: 4 vs 2
    np.testing.assert_allclose(sh.belief[(1, 2)], Q / (1 + Q))
    plain = ShortHorizonStep(PAPER)
    assert plain.open((0, 2), "R", goals) == (1, 2)


def test_sh_step_drives_a_feller_buncher_env_episode() -> None:
    env = FellerBuncherEnv()
    env.reset(seed=0)
    sh = ShortHorizonStep(env.layout)
    sh.open(env.cell, Action.L, env.goal_space)
    prior = [0.142, 0.673, 0.087, 0.098]
    actions = []
    while (
        step := sh.posterior_at(env.cell, env.goal_space, prior, env.action_masks())
    ) is not None:
        actions.append(step.action)
        env.step(step.action)
    assert actions == [Action.L, Action.F]
    assert env.cell == (1, 1)
    assert sh.close_reason is CloseReason.GOAL_REACHED


@pytest.mark.parametrize(
    "config",
    [
        InferenceConfig(),
        InferenceConfig(mode="marginal"),
        InferenceConfig(accumulate=True, hazard=0.1),
    ],
    ids=["argmax", "marginal", "accumulate"],
)
def test_sh_step_aligned_equals_posterior_at_through_random_episodes(
    config: InferenceConfig,
) -> None:
    # Two SH steps in lockstep: ``aligned`` (the protocol's path, which caches what it holds
    # of an unchanged goal space) and ``posterior_at`` (the full record) agree on every step,
    # across grabs and unloads that change G, reopenings and closings.
    env = FellerBuncherEnv(max_steps=200)
    fast, full = ShortHorizonStep(env.layout, config), ShortHorizonStep(env.layout, config)
    rng = np.random.default_rng(5)
    compared = closings = 0
    for episode in range(20):
        env.reset(seed=episode)
        fast.reset()
        full.reset()
        done = False
        while not done:
            mask = env.action_masks()
            if rng.random() < 0.15:  # a direct human action opens a new step
                action = int(rng.choice(np.flatnonzero(mask)))
                assert fast.open(env.cell, action, env.goal_space) == full.open(
                    env.cell, action, env.goal_space
                )
            prior = rng.dirichlet(np.ones(4))
            a = fast.aligned(env.cell, env.goal_space, prior, mask)
            b = full.posterior_at(env.cell, env.goal_space, prior, mask)
            assert (a is None) == (b is None) and fast.close_reason == full.close_reason
            if a is None or b is None:
                closings += fast.close_reason is not None
                action = int(rng.choice(np.flatnonzero(mask)))
            else:
                assert a.goal == b.goal
                assert list(a.likelihoods) == list(b.likelihoods)
                assert list(a.posterior) == list(b.posterior)
                compared += 1
                action = b.action if rng.random() < 0.8 else int(rng.choice(np.flatnonzero(mask)))
            _, _, terminated, truncated, _ = env.step(action)
            done = terminated or truncated
    assert compared > 200 and closings > 20


def test_sh_step_errors() -> None:
    sh = ShortHorizonStep(PAPER)
    with pytest.raises(InvalidActionError, match="impermissible"):
        sh.open((0, 0), "B", PAPER_G)
    with pytest.raises(LayoutError, match="outside the band"):
        sh.open((0, 10), "L", PAPER_G)
    assert not sh.is_open
