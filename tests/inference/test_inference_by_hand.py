"""Goal inference (Eq. 2), likelihoods (Eq. 3) and posterior (Eq. 1) against hand-computed values.

See :mod:`inference_kit` for the 1s-and-qs rule the expected values follow.
"""

from __future__ import annotations

import inspect
import math

import numpy as np
import pytest
from inference_kit import PAPER, PAPER_G, PAPER_PRIOR, Q

from shared_autonomy.env import Action, geometry
from shared_autonomy.errors import ConfigError
from shared_autonomy.inference import (
    DegeneratePosteriorWarning,
    InferenceConfig,
    ShortHorizonStep,
    action_masks,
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
from shared_autonomy.inference.one_state import posterior_one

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


def test_degenerate_posterior_returns_the_likelihood_with_a_warning() -> None:
    # All prior mass on B, which leaves the band at [0, 0]: the evidence alone decides, on
    # permissible actions only (the prior came back, and its argmax was B).
    with pytest.warns(DegeneratePosteriorWarning, match="returned the likelihood"):
        step = explain_step(PAPER, (0, 0), "L", PAPER_G, [0.0, 0.0, 0.0, 1.0])
    lik = np.array(step.likelihoods)
    np.testing.assert_allclose(step.posterior, lik / lik.sum())
    assert step.posterior[3] == 0.0 and step.action == 0 and step.degenerate
    with pytest.warns(DegeneratePosteriorWarning):  # a prior of zeros: a distribution still
        zeros = explain_step(PAPER, (0, 6), "R", PAPER_G, [0.0, 0.0, 0.0, 0.0])
    assert sum(zeros.posterior) == pytest.approx(1.0) and zeros.posterior[0] == 0.0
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
        lik = likelihoods(PAPER, (0, 0), (1, 1))
        post = posterior([[0.0, 0.0, 0.0, 1.0], PAPER_PRIOR], lik)
    assert post[0].tolist() == (lik / lik.sum()).tolist()
    assert post[0].tolist() == list(posterior_one([0.0, 0.0, 0.0, 1.0], lik.tolist())[0])
    with pytest.warns(DegeneratePosteriorWarning):  # no evidence either: the prior, not NaN
        flat = posterior([0.25] * 4, [0.0] * 4)
    assert flat.tolist() == [0.25] * 4 == posterior_one([0.25] * 4, [0.0] * 4)[0]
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
    # a switch goes only to goals still in the space: 0.5 · [1, 0, 0] + 0.5 · [½, ½, 0]
    # = [0.75, 0.25, 0], times the evidence [½, ½, 0] and renormalised (not [0.8, 0.2, 0], the
    # switch spread over all three)
    np.testing.assert_allclose(
        update_goal_belief([1.0, 0.0, 0.0], [0.5, 0.5, 0.0], 0.5, goal_mask=[True, True, False]),
        [0.75, 0.25, 0.0],
    )


def test_helpers() -> None:
    assert manhattan((0, 0), (2, -3)).tolist() == 5
    assert successor(PAPER, (0, 0), 2).tolist() == [1, 0]
    assert action_masks(PAPER, [(0, 6), (3, -3)]).tolist() == [
        [False, True, True, False],
        [True, False, False, True],
    ]
    mixed = mix_likelihoods([1.0, 0.0], [[0.5, 0.5, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])
    assert mixed.tolist() == [0.5, 0.5, 0.0, 0.0]


def test_checked_distance_and_successor_are_the_geometry() -> None:
    # inference.manhattan and inference.successor check their input, then ask env.geometry.
    cells = [(0, 0), (2, -3), (3, 6)]
    for a in cells:
        for b in cells:
            assert int(manhattan(a, b)) == geometry.manhattan(a, b)
        for code in np.flatnonzero(action_masks(PAPER, a)).tolist():
            assert tuple(successor(PAPER, a, code).tolist()) == geometry.next_cell(a, code)
    assert manhattan((0.0, 1.0), (2, 4)).tolist() == 5  # integral floats are cells
    with pytest.raises(ConfigError, match="integer cell coordinates"):
        manhattan((0.5, 0), (1, 1))
    with pytest.raises(ConfigError, match=r"a has shape \(3,\)"):
        manhattan((0, 0, 0), (1, 1))
