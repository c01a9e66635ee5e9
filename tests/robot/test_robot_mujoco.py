"""The simulated Kinova Jaco: reach, undo, grab and release, a full episode, frames, and
agreement with the grid backend. One model serves every test (module-scoped fixture)."""

from __future__ import annotations

import itertools
from collections.abc import Iterator

import numpy as np
import pytest

pytest.importorskip("mujoco")
pytest.importorskip("ruckig")
pytest.importorskip("dm_control")

from shared_autonomy.env import FellerBuncherEnv, load_layout
from shared_autonomy.env.greedy import greedy_actions
from shared_autonomy.errors import ConfigError, RobotLost, UnreachablePose
from shared_autonomy.robot import FrameSource, GridBackend, Motion, RobotBackend, Workspace
from shared_autonomy.robot.backend import CellBackend, MoveOutcome
from shared_autonomy.robot.mujoco_jaco import MujocoJacoBackend, kinova_assets

TOLERANCE_MM = 5.0


@pytest.fixture(scope="module")
def jaco() -> Iterator[MujocoJacoBackend]:
    backend = MujocoJacoBackend("paper")
    yield backend
    backend.close()


def _serpentine(rings: int, lo: int, hi: int, start: tuple[int, int]) -> list[tuple[int, int]]:
    """Cells visited one step at a time from ``start`` so that every cell is visited."""
    cells = [start]
    r, t = start
    while t > lo:
        t -= 1
        cells.append((r, t))
    for ring in range(rings):
        if ring > 0:
            r += 1
            cells.append((r, t))
        target = hi if t == lo else lo
        step = 1 if target > t else -1
        while t != target:
            t += step
            cells.append((r, t))
    return cells


def test_the_model_comes_from_the_installed_dm_control_wheel(jaco: MujocoJacoBackend) -> None:
    folder = kinova_assets()
    assert (folder / "jaco_hand.xml").is_file()
    assert "site-packages" in str(folder) or "dist-packages" in str(folder)
    assert isinstance(jaco, RobotBackend) and isinstance(jaco, FrameSource)
    assert jaco.model.nu == 15  # 6 position + 6 velocity servos, 3 fingers
    # world, base, six links, hand, three fingers with their tips, one body per object
    assert jaco.model.nbody == 15 + len(jaco.layout.objects)


def test_every_cell_of_the_paper_layout_is_reached_within_5_mm(jaco: MujocoJacoBackend) -> None:
    layout = jaco.layout
    assert jaco.home().reached
    path = _serpentine(layout.rings, *layout.sectors, start=layout.start)
    assert len(set(path)) == layout.n_cells
    for a, b in itertools.pairwise(path):
        outcome = jaco.move(a, b)
        measured = np.linalg.norm(
            jaco.end_effector() - jaco.poses.position(b, jaco.poses.workspace.travel_height)
        )
        assert outcome.motion is Motion.MOVE and outcome.target == b
        assert outcome.cell == b, f"{a}→{b} ended in {outcome.cell}"
        assert outcome.reached and outcome.error_mm <= TOLERANCE_MM
        assert 1000 * measured == pytest.approx(outcome.error_mm, abs=1e-6)
        assert outcome.duration_s > 0.2


def test_every_cell_has_a_grasp_pose_clear_of_the_floor(jaco: MujocoJacoBackend) -> None:
    layout, poses = jaco.layout, jaco.poses
    reference = jaco.joint_positions()
    for index in range(layout.n_cells):
        cell = layout.cell_at(index)
        point = poses.position(cell, poses.workspace.grasp_height)
        solution = jaco.kinematics.solve(point, poses.approach(cell), reference)
        assert solution.valid, cell
        position, rotation = jaco.kinematics.forward(solution.q)
        assert np.linalg.norm(position - point) <= 2e-4
        assert rotation[:, 2] == pytest.approx([0.0, 0.0, -1.0], abs=1e-2)
        # continuous joints are wrapped to the turn nearest the reference
        free = ~jaco.kinematics.limited
        assert (np.abs(solution.q - reference)[free] <= np.pi + 1e-9).all()


def test_undo_returns_within_5_mm_of_the_previous_pose(jaco: MujocoJacoBackend) -> None:
    jaco.home()
    jaco.move((0, 0), (0, 1))
    for a, b in (((0, 1), (0, 2)), ((0, 2), (1, 2)), ((1, 2), (1, 1))):
        before = jaco.end_effector()
        joints = jaco.joint_positions()
        jaco.move(a, b)
        assert np.linalg.norm(jaco.end_effector() - before) > 0.05
        outcome = jaco.undo()
        assert outcome.motion is Motion.UNDO and outcome.cell == a and outcome.reached
        assert 1000 * np.linalg.norm(jaco.end_effector() - before) <= TOLERANCE_MM
        assert jaco.joint_positions() == pytest.approx(joints, abs=0.02)
        jaco.move(a, b)


def test_undo_of_a_grab_puts_the_object_back(jaco: MujocoJacoBackend) -> None:
    jaco.home()
    jaco.move((0, 0), (1, 0))
    jaco.grab((1, 0))
    assert jaco.object_positions()[1, 2] > 0.1  # lifted
    jaco.undo()
    assert jaco.cell == (0, 0) and jaco.carried == ()
    assert jaco.measured_object_cells()[1] == (1, 0)
    resting = jaco.object_positions()[1]
    assert resting[2] == pytest.approx(0.5 * jaco.settings.object_height, abs=0.003)
    assert np.linalg.norm(resting[:2] - jaco.poses.position((1, 0), 0.0)[:2]) < 0.01


def test_a_grab_with_nothing_between_the_fingers_stops_the_episode(
    jaco: MujocoJacoBackend,
) -> None:
    """It returned ``reached=False``, which nobody read: the books counted the tree carried,
    and the arm went on to "release" it at storage."""
    mujoco = pytest.importorskip("mujoco")
    jaco.home()
    jaco.move((0, 0), (1, 0))
    adr = int(jaco.model.joint("object_1").qposadr[0])
    outward = jaco.poses.position((1, 0), 0.0)[:2] / jaco.poses.radius(1)
    jaco.data.qpos[adr : adr + 2] += 0.05 * outward  # the tree was knocked 5 cm outward
    mujoco.mj_forward(jaco.model, jaco.data)
    with pytest.raises(RobotLost, match=r"grab at \[1, 0\]: the fingers closed on nothing"):
        jaco.grab((1, 0))
    assert jaco.carried == () and jaco.object_cells()[1] == (1, 0)  # the books: standing
    assert not jaco.data.eq_active.any()
    assert jaco.object_positions()[1, 2] == pytest.approx(
        0.5 * jaco.settings.object_height, abs=0.003
    )
    jaco.home()
    assert jaco.measured_object_cells() == list(jaco.layout.objects)


def _store_tree(robot: CellBackend) -> list[MoveOutcome]:
    robot.home()
    steps = [((0, 0), (1, 0)), ((1, 0), (1, -1)), ((1, -1), (1, -2)), ((1, -2), (0, -2))]
    outcomes = [robot.move(*steps[0]), robot.grab((1, 0))]
    outcomes += [robot.move(a, b) for a, b in steps[1:]]
    outcomes.append(robot.release((0, -2)))
    return outcomes


def test_grab_and_release_move_the_object_body_to_storage(jaco: MujocoJacoBackend) -> None:
    before = jaco.object_positions().copy()
    outcomes = _store_tree(jaco)
    assert all(o.reached for o in outcomes)
    grab, release = outcomes[1], outcomes[-1]
    assert (grab.motion, grab.objects, release.objects) == (Motion.GRAB, (1,), (1,))
    storage = load_layout("paper").storage
    assert jaco.measured_object_cells() == [(1, 1), storage, (1, 4)]
    after = jaco.object_positions()
    assert after[1, 2] == pytest.approx(0.5 * jaco.settings.object_height, abs=0.003)
    assert np.linalg.norm(after[1, :2] - jaco.poses.position(storage, 0.0)[:2]) < 0.01
    assert after[[0, 2]] == pytest.approx(before[[0, 2]], abs=1e-3)  # the others stayed put
    assert not jaco.data.eq_active.any()  # nothing welded once released


def test_a_full_episode_ends_with_every_object_at_storage(jaco: MujocoJacoBackend) -> None:
    env = FellerBuncherEnv(layout="paper")
    env.reset(seed=0)
    jaco.home()
    done, outcomes = False, []
    while not done:
        before = env.cell
        _, _, terminated, truncated, info = env.step(int(greedy_actions(env.tables, env.state)[0]))
        outcomes.append(jaco.move(before, info["cell"]))
        if info["grabbed"]:
            outcomes.append(jaco.grab(info["cell"]))
        if info["unloaded"]:
            outcomes.append(jaco.release(info["cell"]))
        done = terminated or truncated
    assert terminated
    assert jaco.measured_object_cells() == [env.layout.storage] * 3
    heights = jaco.object_positions()[:, 2]
    assert heights == pytest.approx(np.full(3, 0.5 * jaco.settings.object_height), abs=0.003)
    assert all(o.reached and o.error_mm <= TOLERANCE_MM for o in outcomes)
    spots = jaco.object_positions()[:, :2]
    gaps = [np.linalg.norm(spots[i] - spots[j]) for i in range(3) for j in range(i + 1, 3)]
    assert min(gaps) > 2 * jaco.settings.object_radius  # side by side, not stacked


def test_a_rendered_frame_is_a_real_image(jaco: MujocoJacoBackend) -> None:
    jaco.home()
    frame = jaco.render(160, 120)
    assert frame.shape == (120, 160, 3) and frame.dtype == np.uint8
    assert frame.std() > 10.0
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 100
    jaco.move((0, 0), (0, 1))
    jaco.move((0, 1), (0, 2))
    moved = jaco.render(160, 120)
    assert np.abs(moved.astype(int) - frame.astype(int)).sum() > 0  # the arm moved in view


def test_grid_and_mujoco_give_the_same_cell_sequence(jaco: MujocoJacoBackend) -> None:
    """The same decisions, with two overrides (undo), on both backends."""
    env = FellerBuncherEnv(layout="paper")
    env.reset(seed=0)
    grid = GridBackend("paper")
    sequences: dict[str, list[tuple[int, int]]] = {"grid": [], "mujoco": []}
    robots: dict[str, CellBackend] = {"grid": grid, "mujoco": jaco}
    for robot in robots.values():
        robot.home()
    for step in range(12):
        snapshot = env.snapshot()
        before = env.cell
        _, _, _, _, info = env.step(int(greedy_actions(env.tables, env.state)[0]))
        override = step in (0, 5)
        for name, robot in robots.items():
            sequences[name].append(robot.move(before, info["cell"]).cell)
            if info["grabbed"]:
                sequences[name].append(robot.grab(info["cell"]).cell)
            if info["unloaded"]:
                sequences[name].append(robot.release(info["cell"]).cell)
            if override:
                sequences[name].append(robot.undo().cell)
        if override:
            env.restore(snapshot)
    assert sequences["grid"] == sequences["mujoco"]
    assert len(sequences["grid"]) > 12
    assert jaco.carried == grid.carried
    assert jaco.measured_object_cells() == [
        c if c is not None else jaco.cell for c in grid.object_cells().values()
    ]


def test_a_grab_whose_lift_is_out_of_reach_lets_go() -> None:
    """The weld stayed on when the lift failed: the books left the tree standing, the hand
    held it, and the session's undo carried it away."""
    robot = MujocoJacoBackend("paper", workspace=Workspace(carry_height=0.9))
    robot.home()
    robot.move((0, 0), (1, 0))
    with pytest.raises(UnreachablePose):
        robot.grab((1, 0))
    assert not robot.data.eq_active.any() and robot.carried == ()
    robot.undo()
    assert (
        robot.measured_object_cells()
        == list(robot.layout.objects)
        == [robot.object_cells()[k] for k in range(3)]
    )


def test_an_unreachable_band_is_refused() -> None:
    with pytest.raises(UnreachablePose, match="out of the Jaco's reach") as caught:
        MujocoJacoBackend("paper", workspace=Workspace(min_reach=1.1, max_reach=1.5))
    assert not isinstance(caught.value, ConfigError)


def test_a_frame_larger_than_the_offscreen_buffer_is_a_setting_error(
    jaco: MujocoJacoBackend,
) -> None:
    with pytest.raises(ConfigError, match="offscreen buffer holds at most"):
        jaco.render(4000, 3000)
