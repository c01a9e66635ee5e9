"""The grid backend: the protocol, its books mirroring the cell world, undo, errors."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shared_autonomy.env import FellerBuncherEnv, available_layouts
from shared_autonomy.env.greedy import greedy_actions
from shared_autonomy.errors import ConfigError, DependencyNotInstalled, InvalidActionError
from shared_autonomy.robot import (
    FrameSource,
    GridBackend,
    Motion,
    RobotBackend,
    make_backend,
)
from shared_autonomy.robot._optional import require


def test_grid_backend_satisfies_the_protocol() -> None:
    robot = GridBackend("paper")
    assert isinstance(robot, RobotBackend)
    assert not isinstance(robot, FrameSource)
    assert isinstance(make_backend("grid", "lab"), GridBackend)


def _drive(env: FellerBuncherEnv, robot: RobotBackend, action: int) -> dict[str, object]:
    before = env.cell
    _, _, terminated, truncated, info = env.step(action)
    outcome = robot.move(before, info["cell"])
    assert (outcome.motion, outcome.cell, outcome.reached) == (Motion.MOVE, info["cell"], True)
    if info["grabbed"]:
        robot.grab(info["cell"])
    if info["unloaded"]:
        robot.release(info["cell"])
    info["done"] = terminated or truncated
    return info


@pytest.mark.parametrize("layout", available_layouts())
def test_greedy_episode_ends_with_every_object_at_storage(layout: str) -> None:
    env = FellerBuncherEnv(layout=layout)
    env.reset(seed=0)
    robot = GridBackend(env.layout)
    assert robot.home().cell == env.layout.start
    done = False
    while not done:
        done = bool(_drive(env, robot, int(greedy_actions(env.tables, env.state)[0]))["done"])
    assert int(env.state.stored[0]) == len(env.layout.objects)
    assert set(robot.object_cells().values()) == {env.layout.storage}
    assert robot.carried == ()


def _books_match(env: FellerBuncherEnv, robot: GridBackend) -> None:
    state = env.state
    assert robot.cell == env.cell
    assert len(robot.carried) == int(state.carried[0])
    cells = robot.object_cells()
    for k, cell in enumerate(env.layout.objects):
        standing = bool(state.on_ground[0, k])
        assert (cells[k] == cell) == standing
    stored = sum(1 for c in cells.values() if c == env.layout.storage)
    assert stored == int(state.stored[0])


@settings(max_examples=60, deadline=None)
@given(
    layout=st.sampled_from(available_layouts()),
    plan=st.lists(st.tuples(st.integers(0, 3), st.booleans()), min_size=1, max_size=60),
)
def test_books_mirror_the_world_under_moves_and_overrides(
    layout: str, plan: list[tuple[int, bool]]
) -> None:
    """Random permissible actions; some overridden: the world restores s, the robot undoes."""
    env = FellerBuncherEnv(layout=layout)
    env.reset(seed=1)
    robot = GridBackend(env.layout)
    robot.home()
    for choice, override in plan:
        allowed = np.flatnonzero(env.action_masks())
        action = int(allowed[choice % len(allowed)])
        snapshot = env.snapshot()
        info = _drive(env, robot, action)
        if override:
            env.restore(snapshot)
            outcome = robot.undo()
            assert outcome.motion is Motion.UNDO and outcome.cell == env.cell
        _books_match(env, robot)
        if info["done"] and not override:
            break


def test_undo_reverses_grab_and_release() -> None:
    robot = GridBackend("paper")
    robot.home()
    robot.move((0, 0), (1, 0))
    assert robot.grab((1, 0)).objects == (1,)
    robot.move((1, 0), (1, -1))
    robot.move((1, -1), (1, -2))
    robot.move((1, -2), (0, -2))
    assert robot.release((0, -2)).objects == (1,)
    assert robot.object_cells()[1] == (0, -2)
    back = robot.undo()  # the unload and the move onto storage
    assert (back.cell, robot.carried, robot.object_cells()[1]) == ((1, -2), (1,), None)
    for _ in range(3):
        robot.undo()
    assert (robot.cell, robot.carried, robot.object_cells()[1]) == ((0, 0), (), (1, 0))


def test_release_fills_distinct_spots_in_storage() -> None:
    robot = GridBackend("paper")
    robot.home()
    robot.move((0, 0), (1, 0))
    robot.grab((1, 0))
    robot.move((1, 0), (1, 1))  # the tree at [1, 1] cannot be grabbed: capacity is 1
    with pytest.raises(InvalidActionError, match="capacity"):
        robot.grab((1, 1))
    robot.move((1, 1), (1, 0))
    robot.move((1, 0), (0, 0))
    robot.release((0, 0))
    robot.move((0, 0), (1, 0))
    robot.move((1, 0), (1, 1))
    robot.grab((1, 1))
    robot.move((1, 1), (1, 0))
    robot.move((1, 0), (0, 0))
    robot.release((0, 0))
    spots = {robot.object_spots()[k] for k in (0, 1)}
    assert None not in spots and len(spots) == 2
    assert {s.cell for s in spots if s is not None} == {(0, 0)}


def test_protocol_misuse_names_the_problem() -> None:
    robot = GridBackend("paper")
    robot.home()
    with pytest.raises(InvalidActionError, match="is at"):
        robot.move((1, 0), (1, 1))
    with pytest.raises(InvalidActionError, match="neighbouring cell"):
        robot.move((0, 0), (1, 1))
    # Jumps, staying put and non-integer cells were accepted (a ros-arm ran one long arc).
    for start, end in [((0, 0), (0, 5)), ((0, 0), (3, 0)), ((0, 0), (0, 0))]:
        with pytest.raises(InvalidActionError, match="neighbouring cell, one ring"):
            robot.move(start, end)
    for cell in [(0.7, 0), (True, 0)]:
        with pytest.raises(InvalidActionError, match="must be a pair"):
            robot.move(cell, (1, 0))  # type: ignore[arg-type]
    assert robot.move((np.int64(0), np.int64(0)), (1, 0)).target == (1, 0)  # numpy ints are ints
    robot.undo()
    with pytest.raises(InvalidActionError, match="outside layout"):
        robot.move((0, 0), (-1, 0))
    with pytest.raises(InvalidActionError, match="no object stands"):
        robot.grab((0, 0))
    with pytest.raises(InvalidActionError, match="hand is empty"):
        robot.release((0, 0))
    with pytest.raises(InvalidActionError, match="no move to undo"):
        robot.undo()
    with pytest.raises(InvalidActionError, match="current cell"):
        robot.grab((1, 0))
    with pytest.raises(ConfigError, match="not one of"):
        make_backend("ros", "paper")
    with pytest.raises(ConfigError, match="no settings"):
        make_backend("grid", "paper", render=True)


def test_home_restores_the_start_of_an_episode() -> None:
    robot = GridBackend("paper")
    robot.home()
    robot.move((0, 0), (1, 0))
    robot.grab((1, 0))
    outcome = robot.home()
    assert (outcome.motion, outcome.cell, outcome.duration_s) == (Motion.HOME, (0, 0), 0.0)
    assert robot.carried == () and robot.object_cells()[1] == (1, 0)


def test_missing_extra_explains_the_install() -> None:
    with pytest.raises(
        DependencyNotInstalled, match=r"pip install 'shared-autonomy\[robot\]'"
    ) as caught:
        require("shared_autonomy_no_such_package")
    assert caught.value.extra == "robot" and not isinstance(caught.value, ConfigError)


def test_missing_jaco_model_names_the_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    import importlib.util

    from shared_autonomy.robot.scene import kinova_assets

    monkeypatch.setattr(importlib.util, "find_spec", lambda name: None)
    with pytest.raises(DependencyNotInstalled, match="dm-control") as caught:
        kinova_assets()
    assert caught.value.extra == "robot"


def test_a_study_on_the_arm_refuses_a_layout_its_storage_cannot_hold() -> None:
    from shared_autonomy.errors import LayoutError
    from shared_autonomy.study import StudyConfig

    with pytest.raises(LayoutError, match=r"layout 'wide': its storage cell \[0, -5\] holds 1"):
        StudyConfig(layout="wide", robot="mujoco")
    assert StudyConfig(layout="wide").robot == "grid"  # the cell world has no such limit
