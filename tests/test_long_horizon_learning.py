"""Long-horizon fine-tuning learns the person (issue 13 part 6), on the shipped π0.

A strict person whom π0 suits least (they reach in or out before slewing, π0 slews first: it
gets about 0.28 of their +1s) rates every action in EXP-2 for ten episodes, each followed by
the shared PPO's update on the default settings. The known answer: the policy learns their
route within a few episodes, and the first update does not make it worse for them. With the
KL stop the update had before (``target_kl`` 0.02) the same person is still half-way after
ten episodes: the reason the default is SB3's "no KL stop" (README, "The long-horizon update").
"""

from __future__ import annotations

import math

import pytest

from shared_autonomy.buffer import BufferConfig, SharedRolloutBuffer
from shared_autonomy.channels import EXPERIMENTS
from shared_autonomy.env import FellerBuncherEnv
from shared_autonomy.operators import OperatorParams, SimulatedOperator
from shared_autonomy.policy.shipped import load_base_policy
from shared_autonomy.session import Session
from shared_autonomy.sppo import SharedPPO, SPPOConfig

EPISODES = 10


def _learn(order: tuple[int, ...], sppo: SPPOConfig) -> list[tuple[float, int]]:
    """Satisfaction and length of each of the ten EXP-2 episodes of one reach-first person."""
    policy = load_base_policy("paper")
    env = FellerBuncherEnv(layout="paper", encoder=policy.encoder_name)
    person = OperatorParams(
        leniency=0.0,
        override_propensity=0.05,
        arc_first=False,
        feedback_noise=0.0,
        mistake_rate=0.0,
        goal_change_rate=0.0,
        order=order,
    )
    session = Session(env, policy, SimulatedOperator(person, seed=1), EXPERIMENTS["EXP-2"])
    learner, buffer = SharedPPO(sppo), SharedRolloutBuffer(BufferConfig())
    episodes = []
    for lh_step in range(EPISODES):
        result = session.run_episode(seed=100 + lh_step, lh_step=lh_step)
        episodes.append((result.satisfaction, result.length))  # the §6.3 rate
        assert learner.update(policy, buffer, result.transitions).accepted
    return episodes


@pytest.mark.parametrize("order", [(0, 1, 2), (2, 1, 0)])
def test_the_default_update_learns_a_strict_persons_route(order: tuple[int, ...]) -> None:
    episodes = _learn(order, SPPOConfig())
    satisfaction = [s for s, _ in episodes]
    assert satisfaction[0] < 0.35, episodes  # π0 slews first; this person reaches first
    assert satisfaction[1] >= satisfaction[0] - 0.05, episodes  # the first update: not worse
    assert min(satisfaction[-3:]) >= 0.9, episodes  # learned: nearly every proposal is theirs
    assert max(length for _, length in episodes[-3:]) <= 30, episodes  # the optimum is 26


@pytest.mark.parametrize("order", [(0, 1, 2), (2, 1, 0)])
def test_a_kl_stop_of_0_02_leaves_the_same_person_half_way(order: tuple[int, ...]) -> None:
    assert math.isinf(SPPOConfig().target_kl)
    episodes = _learn(order, SPPOConfig(target_kl=0.02))
    assert max(s for s, _ in episodes[-3:]) < 0.7, episodes
