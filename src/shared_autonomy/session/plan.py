"""The autonomy's plan, shown beside its proposal: where the robot would go from here if
nobody stepped in (SPEC §4: "the autonomy-to-human channel shows the proposed action and the
plan").

The plan is the proposed action, then at each state it reaches the policy's most likely
action there, played on a copy of the world (the world itself and the robot do not move), up
to :data:`PLAN_STEPS` moves or the first grab, unload or end of the episode: the next leg of
the task as the autonomy sees it now. Beyond the proposal it is π0's own continuation; an
open short-horizon step shapes the proposal, not the moves after it. The console draws it;
the simulated operators do not read it, and it is computed only for an operator that shows
it (:attr:`~shared_autonomy.operators.base.Operator.shows_plan`).

>>> from shared_autonomy.env import Action, FellerBuncherEnv
>>> from shared_autonomy.session import UniformPolicy
>>> env = FellerBuncherEnv()
>>> _ = env.reset(seed=0)
>>> planned_cells(env, UniformPolicy(), int(Action.F))  # the tree at [1, 0] is grabbed
((1, 0),)
>>> planned_cells(env, UniformPolicy(), int(Action.L), steps=3)  # L, then the first best: L
((0, 1), (0, 2), (0, 3))
"""

from __future__ import annotations

import numpy as np

from shared_autonomy.env.feller_buncher import FellerBuncherEnv
from shared_autonomy.env.layout import Cell
from shared_autonomy.env.world import step_one
from shared_autonomy.session.decision import PolicyLike

PLAN_STEPS = 6
"""Most moves a plan shows: the next leg of a paper-layout trip (the far tree is 5 away)."""


def planned_cells(
    env: FellerBuncherEnv, policy: PolicyLike, first: int, steps: int = PLAN_STEPS
) -> tuple[Cell, ...]:
    """The cells the robot would move through from ``env``'s state if it took ``first`` and
    then, at each state reached, ``policy``'s most likely action (ties: the lowest code), up
    to ``steps`` moves or the first grab, unload or end of the episode."""
    tables, layout = env.tables, env.layout
    state = env.state.copy()
    size = env.encoder.size(tables)
    cells: list[Cell] = []
    action = int(first)
    for _ in range(steps):
        events = step_one(tables, state, action)
        here = int(state.cell[0])
        cells.append(layout.cell_at(here))
        ended = int(state.stored[0]) == tables.n_objects or int(state.steps[0]) >= env.max_steps
        if events.grabbed or events.unloaded or ended:
            break
        obs = env.encoder.encode_one(tables, state, size)
        action = int(np.argmax(policy.probabilities(obs, tables.masks[here])))
    return tuple(cells)
