"""The paper's intentionally sub-optimal base policy π0 (§7.1), made by a documented rule."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shared_autonomy.env import FellerBuncherEnv, load_layout
from shared_autonomy.env.world import WorldTables
from shared_autonomy.errors import ConfigError
from shared_autonomy.planner import optimal_plan
from shared_autonomy.policy import Policy, load_base_policy
from shared_autonomy.suboptimal import (
    PAPER_PRIOR_SORTED,
    HabitConfig,
    demonstrator_targets,
    greedy_episode,
    make_suboptimal,
)

#: The paper's §7.1 prior at [0, 0], renormalised over the permissible L, R, F.
PAPER_PRIOR = np.array([0.142, 0.673, 0.087, 0.0]) / (0.142 + 0.673 + 0.087)


def _start_prior(policy: Policy, human_action: int = -1) -> np.ndarray:
    env = FellerBuncherEnv(encoder=policy.encoder_name)
    obs, info = env.reset(seed=0)
    if human_action >= 0:
        env.set_human_action(human_action)
        obs = env.observe()
    return policy.probabilities(obs[None], info["action_mask"][None])[0]


def test_the_shipped_pi0_has_the_papers_prior_at_the_start() -> None:
    """SPEC §5: the paper's prior renormalised over L, R, F (≈ [0.157, 0.746, 0.096, 0]); the
    target is exactly that (it gave F the masked B's weight, 0.107, before), and the imitation
    fits it to a thousandth."""
    targets = demonstrator_targets(load_layout("paper"), HabitConfig())
    np.testing.assert_allclose(targets.probs[targets.start], PAPER_PRIOR, atol=1e-12)
    np.testing.assert_allclose(_start_prior(load_base_policy("paper")), PAPER_PRIOR, atol=0.002)


def test_the_shipped_pi0_gives_the_worked_example_of_7_1() -> None:
    """§7.1 with the shipped π0's own prior: aH = L at [0, 0] → the paper's posterior digits."""
    from shared_autonomy.inference.one_state import explain_step

    prior = _start_prior(load_base_policy("paper")).tolist()
    step = explain_step(load_layout("paper"), (0, 0), "L", [(1, 1), (1, 0), (1, 4)], prior=prior)
    np.testing.assert_allclose(step.posterior, [0.588, 0.051, 0.36, 0.0], atol=0.005)


def test_the_shipped_pi0_succeeds_greedily_but_clearly_above_the_optimum() -> None:
    layout = load_layout("paper")
    steps, success = greedy_episode(load_base_policy("paper"), layout)
    assert success
    assert steps >= 1.3 * optimal_plan(layout).steps


def test_the_shipped_pi0_ignores_human_input_and_was_trained_without_a_human() -> None:
    policy = load_base_policy("paper")
    none = _start_prior(policy)
    for action in range(4):
        np.testing.assert_allclose(_start_prior(policy, action), none, atol=1e-6)
    assert policy.metadata["trainer"] == "shared_autonomy.suboptimal"
    assert policy.metadata["greedy_success"] is True


def test_demonstrator_ranks_by_its_habits_and_the_start_turns_away() -> None:
    layout = load_layout("paper")
    targets = demonstrator_targets(layout, HabitConfig())
    # start: R (farthest from every object), L, F — the paper's order of preference
    assert np.argsort(-targets.probs[targets.start])[:3].tolist() == [1, 0, 2]
    np.testing.assert_allclose(targets.probs.sum(axis=1), 1.0)
    assert (targets.probs[~targets.mask] == 0).all()
    # Every row holds the rank weights of its permissible actions, renormalised.
    row = targets.probs[0][targets.mask[0]]
    weights = np.array(PAPER_PRIOR_SORTED[: row.size])
    np.testing.assert_allclose(np.sort(row)[::-1], weights / weights.sum())
    # Empty-handed at [0, 3] with only the tree at [1, 4] left, the demonstrator reaches out
    # to its habit ring (F), where it slews, instead of slewing on ring 0.
    tables = WorldTables.of(layout)
    states = targets.states
    at = (states.cell == layout.cell_index((0, 3))) & (states.carried == 0)
    only_far = at & (states.on_ground == np.array([False, False, True])).all(axis=1)
    row = np.flatnonzero(only_far)[0]
    assert int(np.argmax(targets.probs[row])) == 2  # F: out to ring 2, then L, then B
    assert tables.layout.rings // 2 == 2


def test_shaping_is_deterministic() -> None:
    layout = load_layout("paper")
    hashes = []
    for _ in range(2):
        policy = Policy(51, seed=4, encoder_name="rich", layout_name="paper")
        make_suboptimal(policy, layout, HabitConfig(steps=40))
        hashes.append(policy.weights_sha256())
    assert hashes[0] == hashes[1]


def test_bad_habit_settings_name_the_field() -> None:
    with pytest.raises(ConfigError, match="rank_weights"):
        HabitConfig(rank_weights=(0.1, 0.2, 0.3, 0.4))
    with pytest.raises(ConfigError, match=r"rank_weights = \(inf, 1, 0\.5, 0\.1\)"):
        HabitConfig(rank_weights=(math.inf, 1, 0.5, 0.1))  # made 559 of 560 targets NaN
    with pytest.raises(ConfigError, match=r"start_prior = \(0\.5, 0\.5, 0\.0, 0\.1\)"):
        HabitConfig(start_prior=(0.5, 0.5, 0.0, 0.1))
    with pytest.raises(ConfigError, match="swing_ring"):
        HabitConfig(swing_ring=9).ring(load_layout("paper"))
    with pytest.raises(ConfigError, match="swing_penalty"):
        HabitConfig(swing_penalty=-1.0)


def test_the_checkpoint_records_every_habit_setting_that_shapes_pi0() -> None:
    """A π0 made with another start prior or discount could not be told, or remade, from its
    checkpoint: both shape the imitation's targets and the critic."""
    from dataclasses import fields

    from shared_autonomy.suboptimal import ShapingReport, SuboptimalResult

    habit = HabitConfig(start_prior=(1.0, 2.0, 3.0, 4.0), gamma=0.9)
    result = SuboptimalResult(
        Policy(51, seed=0), 10, True, ShapingReport(0.0, 0.0, (0.25,) * 4), 30, True, 26
    )
    recorded = result.metadata(load_layout("paper"), habit)["habit"]
    assert isinstance(recorded, dict)
    assert set(recorded) == {f.name for f in fields(HabitConfig)}
    assert recorded["start_prior"] == [1.0, 2.0, 3.0, 4.0] and recorded["gamma"] == 0.9
