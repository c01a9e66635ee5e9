"""Properties of the inference over random layouts and situations; the one-state path and the
batched path give bit-identical numbers."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from inference_kit import MODES, PROPERTY, Case, situations

from shared_autonomy.env import Action
from shared_autonomy.inference import (
    InferenceConfig,
    action_masks,
    align,
    explain_step,
    goal_probabilities,
    infer_goal,
    manhattan,
    successor,
)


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
