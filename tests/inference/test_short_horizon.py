"""The short-horizon step of §3.3: opening, holding ``g*``, closing, accumulated evidence."""

from __future__ import annotations

import numpy as np
import pytest
from inference_kit import PAPER, PAPER_G, PAPER_PRIOR, Q

from shared_autonomy.env import Action, FellerBuncherEnv
from shared_autonomy.errors import InvalidActionError, LayoutError
from shared_autonomy.inference import (
    CloseReason,
    InferenceConfig,
    ShortHorizonStep,
    explain_step,
    goal_likelihoods,
    goal_probabilities,
    mix_likelihoods,
    posterior,
)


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
