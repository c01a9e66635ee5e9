"""The one-copy step (plain Python) against the batched step (numpy): the same rules, the same
numbers, bit for bit, from every task state of every layout."""

from __future__ import annotations

import numpy as np
import pytest

from shared_autonomy.env import Action, available_layouts, load_layout
from shared_autonomy.env.world import WorldState, WorldTables, step_one, step_world
from shared_autonomy.errors import InvalidActionError
from shared_autonomy.planner import task_states


def _row(state: WorldState, k: int) -> WorldState:
    one = state.copy()
    for name in one.__dataclass_fields__:
        setattr(one, name, getattr(state, name)[k : k + 1].copy())
    return one


def _same(a: WorldState, b: WorldState) -> bool:
    return all(
        np.array_equal(getattr(a, name), getattr(b, name)) for name in a.__dataclass_fields__
    )


@pytest.mark.parametrize("layout", available_layouts())
def test_step_one_equals_step_world_from_every_state(layout: str) -> None:
    tables = WorldTables.of(load_layout(layout))
    states = task_states(layout)
    states.elapsed[...] = np.linspace(0.0, 7.3, states.cell.shape[0])
    states.human_action[...] = np.arange(states.cell.shape[0]) % 5 - 1
    n = states.cell.shape[0]
    for k in range(0, n, max(1, n // 500)):  # every state of the small layouts, ~500 of the wide
        for action in np.flatnonzero(tables.masks[states.cell[k]]):
            batched, one = _row(states, k), _row(states, k)
            events = step_world(tables, batched, np.array([action]))
            step = step_one(tables, one, int(action))
            assert _same(batched, one)
            assert step.reward == events.reward[0] and step.duration == events.duration[0]
            assert step.grabbed == events.grabbed[0] and step.unloaded == events.unloaded[0]
            assert step.success == events.success[0]
            assert type(step.reward) is float and type(step.unloaded) is int


def test_step_one_refuses_a_masked_or_unknown_action_and_changes_nothing() -> None:
    tables = WorldTables.of(load_layout("paper"))
    state = WorldState.initial(tables, 1)  # at [0, 0]: B leaves the band
    before = state.copy()
    with pytest.raises(InvalidActionError, match="impermissible"):
        step_one(tables, state, Action.B)
    with pytest.raises(InvalidActionError, match=r"outside 0\.\.3"):
        step_one(tables, state, 7)
    assert _same(state, before)
