"""The optimal planner against hand-worked cases and the environment's own rewards."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shared_autonomy.env import FellerBuncherEnv, Layout, WorldState, WorldTables, load_layout
from shared_autonomy.env.greedy import greedy_actions
from shared_autonomy.env.layout import Geometry
from shared_autonomy.errors import ConfigError
from shared_autonomy.planner import (
    actions_toward,
    optimal_actions,
    optimal_plan,
    step_distance,
    task_states,
    travel_times,
)


def test_one_ring_case_by_hand() -> None:
    layout = Layout(
        name="line", rings=1, sectors=(0, 3), start=(0, 0), objects=((0, 2),), storage=(0, 1)
    )
    plan = optimal_plan(layout)
    # L to the storage (nothing to unload), L to the tree (grab), R back to the storage.
    assert [a.name for a in plan.actions] == ["L", "L", "R"]
    arc = (2.0 + 0.75) * math.radians(18.0) / 0.5
    duration = 3 * arc + 8.0 + 5.0
    assert plan.duration == pytest.approx(duration)
    assert plan.optimal_return == pytest.approx(0.5 + 1.0 - 0.01 * duration)
    assert plan.success and plan.cells[-1] == (0, 1)


def test_paper_plan_replays_in_the_environment() -> None:
    plan = optimal_plan("paper")
    env = FellerBuncherEnv()
    env.reset(seed=0)
    total, terminated = 0.0, False
    for action in plan.actions:
        _, reward, terminated, _, _ = env.step(action)
        total += float(reward)
    assert terminated and total == pytest.approx(plan.optimal_return, abs=1e-12)
    assert plan.cells[0] == (0, 0) and plan.steps == 26


def test_optimal_beats_the_scripted_nearest_goal_autonomy() -> None:
    for name in ("paper", "lab"):
        env = FellerBuncherEnv(layout=name)
        env.reset(seed=0)
        total, done = 0.0, False
        while not done:
            _, reward, terminated, truncated, _ = env.step(
                int(greedy_actions(env.tables, env.state)[0])
            )
            total += float(reward)
            done = terminated or truncated
        assert optimal_plan(name).optimal_return >= total - 1e-12


def test_short_horizon_limits_the_plan() -> None:
    plan = optimal_plan("paper", max_steps=2)
    assert plan.steps == 2 and not plan.success
    # Two steps earn one grab; the cheapest way spends its other move on ring 0, the fastest
    # arc: L to [0, 1] (1.73 s), then F onto the tree at [1, 1] (3 s + 8 s to grab).
    arc0 = 2.75 * math.radians(18.0) / 0.5
    assert [a.name for a in plan.actions] == ["L", "F"]
    assert plan.optimal_return == pytest.approx(0.5 - 0.01 * (arc0 + 3.0 + 8.0))


def test_distances_and_directions() -> None:
    tables = WorldTables.of(load_layout("paper"))
    assert step_distance(tables, (0, 0), (1, 4)) == 5
    start = np.array([tables.start])
    goal = np.array([load_layout("paper").cell_index((1, 4))])
    assert actions_toward(tables, start, goal).tolist() == [[True, False, True, False]]
    times = travel_times(tables)
    np.testing.assert_allclose(times, times.T)
    # Going round on ring 0 is faster than on ring 1: the fastest path dips inward.
    i, j = load_layout("paper").cell_index((1, -3)), load_layout("paper").cell_index((1, 6))
    direct = 9 * tables.move_time[i, 0]
    assert times[i, j] < direct


def test_optimal_actions_cover_every_task_state() -> None:
    state = task_states("paper")
    best = optimal_actions("paper")
    assert isinstance(state, WorldState) and best.shape == (state.cell.shape[0], 4)
    assert best.any(axis=1).all()
    tables = WorldTables.of(load_layout("paper"))
    assert not (best & ~tables.masks[state.cell]).any()


def _big_layout() -> Layout:
    """A valid layout the environment plays, too big to plan exactly: 800 cells × 2 loads
    × 2^12 standing objects over 501 stages (about 27 GB of value table)."""
    objects = tuple((r, t) for r in range(1, 20) for t in range(-20, 20))[:12]
    return Layout(
        name="big", rings=20, sectors=(-20, 19), start=(0, -20), objects=objects,
        storage=(0, 19), max_steps=500, geometry=Geometry(sector_width_deg=9.0),
    )  # fmt: skip


def test_a_layout_too_big_to_plan_is_refused_before_any_memory_is_taken() -> None:
    """The planner used to build its tables whatever their size, and ran the machine out of
    memory on valid layouts; now it names the layout's sizes and the fix up front."""
    from shared_autonomy.planner import PLANNER_BUDGET_BYTES, planner_bytes

    layout = _big_layout()
    assert planner_bytes(layout) > PLANNER_BUDGET_BYTES
    env = FellerBuncherEnv(layout=layout)  # the environment itself plays it
    env.reset(seed=0)
    for call in (optimal_plan, optimal_actions, task_states):
        with pytest.raises(ConfigError, match=r"layout 'big' is too big to plan exactly") as info:
            call(layout)
        assert "task.max_steps" in str(info.value) and "GiB" in str(info.value)


def test_the_planners_memory_estimate_covers_its_measured_peak() -> None:
    """``planner_bytes`` is what the budget is judged on: it must not undercount."""
    import tracemalloc

    from shared_autonomy.planner import planner_bytes

    objects = ((1, -3), (1, 0), (2, 2), (3, -1), (2, -2), (3, 3))
    layout = Layout(
        name="mid", rings=4, sectors=(-3, 3), start=(0, -3), objects=objects, storage=(0, 3),
        capacity=3, max_steps=60,
    )  # fmt: skip
    tracemalloc.start()
    try:
        optimal_actions(layout)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak <= planner_bytes(layout) <= 2 * peak
