"""The autonomy's plan, shown beside its proposal: where the robot would go from here if
nobody stepped in (SPEC §4: "the autonomy-to-human channel shows the proposed action and the
plan").

The plan is the proposed action, then at each state it reaches the action the session itself
would propose there without any human input: π0's probabilities, through the run's
arbitration with the short-horizon step as it stands (a copy of it: an SH step closes when
its goal is reached, as it would). It is played on a copy of the world (the world itself, the
robot, the arbitration's learning and the session's records do not move), up to
:data:`PLAN_STEPS` moves or the first grab, unload or end of the episode: the next leg of the
task as the autonomy sees it now. So the robot keeps to its drawn plan in every condition
while no one steps in; a plan that showed π0's own moves under SHFT or a blend was wrong
there only, which a person could have read the condition from.

The console draws it; the simulated operators do not read it, and it is computed only for an
operator that shows it (:class:`~shared_autonomy.operators.base.ShowsPlan`).

>>> from shared_autonomy.arbitration import make_arbitration
>>> from shared_autonomy.env import Action, FellerBuncherEnv
>>> from shared_autonomy.inference import ShortHorizonStep
>>> from shared_autonomy.session import UniformPolicy
>>> env = FellerBuncherEnv()
>>> _ = env.reset(seed=0)
>>> none, shft = make_arbitration("none", env.layout), ShortHorizonStep(env.layout)
>>> planned_cells(env, UniformPolicy(), none, shft, int(Action.F))  # grabs the tree at [1, 0]
((1, 0),)
>>> planned_cells(env, UniformPolicy(), none, shft, int(Action.L), steps=3)  # then L: first best
((0, 1), (0, 2), (0, 3))
"""

from __future__ import annotations

import copy

import numpy as np

from shared_autonomy.arbitration.base import Arbitration
from shared_autonomy.env.feller_buncher import FellerBuncherEnv
from shared_autonomy.env.layout import Cell
from shared_autonomy.inference.short_horizon import ShortHorizonStep
from shared_autonomy.session.decision import PolicyLike, policy_prior, proposal_of
from shared_autonomy.session.records import situation_of

PLAN_STEPS = 6
"""Most moves a plan shows: the next leg of a paper-layout trip (the far tree is 5 away)."""


def planned_cells(
    env: FellerBuncherEnv,
    policy: PolicyLike,
    arbitration: Arbitration,
    shft: ShortHorizonStep,
    first: int,
    steps: int = PLAN_STEPS,
) -> tuple[Cell, ...]:
    """The cells the robot would move through from ``env``'s state if it took ``first`` and
    then, at each state reached, what ``arbitration`` makes of ``policy`` there with the
    short-horizon step ``shft`` and no human input (its most likely action, ties to the
    lowest code), up to ``steps`` moves or the first grab, unload or end of the episode.
    Nothing of ``env``, ``arbitration`` or ``shft`` changes."""
    ahead = copy.copy(shft)  # its attributes are replaced, never changed in place
    real = env.state
    env.state = real.copy()  # the world ahead, on a copy; the real one is put back below
    cells: list[Cell] = []
    action = int(first)
    try:
        for _ in range(steps):
            done = env.advance(action)
            cells.append(env.cell)
            if done.events.grabbed or done.events.unloaded or done.terminated or done.truncated:
                break
            mask = env.action_masks()
            prior = policy_prior(policy, done.obs, mask)
            answer = arbitration.arbitrate(situation_of(env, prior, mask, None, ahead))
            action = proposal_of(np.asarray(answer.probs, dtype=np.float64))
    finally:
        env.state = real
    return tuple(cells)
