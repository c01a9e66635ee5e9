"""A simulated Kinova Jaco arm in MuJoCo executing the cell world's decisions (Block VIII).

The paper ran its study on a Kinova Jaco-2 (§4, Figure 4 Blocks II–III: trajectory
planning and reference tracking; §5.2.3, the manipulation layer). This backend reproduces
that chain in simulation:

* **Scene** — the Jaco arm and hand from the installed ``dm-control`` wheel, the cell band,
  the objects and a storage pad (:mod:`~shared_autonomy.robot.scene`); settings in
  :class:`~shared_autonomy.robot.jaco_config.JacoConfig`.
* **Cells to poses** — :class:`~shared_autonomy.robot.poses.CellPoses` maps each cell to a
  key point of the arm's workspace; the hand points down with its x axis radial.
* **Planning** — option O1 moves along a ring follow the envelope arc, radial moves go
  straight: Cartesian waypoints a centimetre apart, each solved by damped least squares on
  the site Jacobian (:mod:`~shared_autonomy.robot.ik`), then a jerk-limited Ruckig profile
  along the joint path within the Jaco's joint velocity limits
  (:mod:`~shared_autonomy.robot.trajectory`). Option O2 grab and release lower the hand
  straight down, close or open the fingers, and lift.
* **Tracking** — the position and velocity servos of every arm joint follow the reference,
  gravity compensated; after the reference ends the arm settles until it is within a
  millimetre or a timeout passes, and the remaining end-effector error is reported.
* **Grasping** — the robust choice: when the fingers have closed with the object between
  them (its axis within ``grasp_radius`` of the grip point) a weld constraint between the
  hand and the object is switched on; releasing switches it off and the object settles on
  the floor. Carried objects do not collide (the hand holds them through the weld).
* **Rendering** — offscreen, with the OpenGL backend :func:`~shared_autonomy.robot.gl.choose_gl`
  picks (EGL, else OSMesa) before MuJoCo is first imported.

Every call returns when the simulated motion is done; ``duration_s`` is simulated time.
A grab whose weld could not engage (nothing between the fingers) raises
:class:`~shared_autonomy.errors.RobotLost`, the fingers reopened and the object left standing
(as in the books, which do not book it carried).
A pose the arm cannot reach raises :class:`~shared_autonomy.errors.UnreachablePose`; a
missing ``robot`` extra, :class:`~shared_autonomy.errors.DependencyNotInstalled`.

>>> settings = JacoConfig()
>>> settings.substeps, settings.reach_tolerance       # 5 physics steps per servo update
(5, 0.005)
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from shared_autonomy.env.layout import Cell, Layout
from shared_autonomy.errors import RobotLost, UnreachablePose
from shared_autonomy.robot._optional import require
from shared_autonomy.robot.backend import CellBackend, Motion, MoveOutcome, Spot
from shared_autonomy.robot.gl import OffscreenRenderer, choose_gl
from shared_autonomy.robot.grasp import WeldGrasp
from shared_autonomy.robot.ik import ArmKinematics
from shared_autonomy.robot.jaco_config import JacoConfig
from shared_autonomy.robot.poses import CellPoses, Workspace
from shared_autonomy.robot.scene import (
    ARM_JOINTS,
    CLEARANCE_BODIES,
    FINGER_JOINTS,
    GRIP_SITE,
    HAND_BODY,
    SceneIds,
    build_scene,
    kinova_assets,
)
from shared_autonomy.robot.trajectory import (
    SampledTrajectory,
    joint_trajectory,
    path_trajectory,
)

Vector = NDArray[np.float64]
Frame = NDArray[np.uint8]

__all__ = [
    "ARM_JOINTS",
    "CLEARANCE_BODIES",
    "FINGER_JOINTS",
    "GRIP_SITE",
    "HAND_BODY",
    "JacoConfig",
    "MujocoJacoBackend",
    "build_scene",
    "choose_gl",
    "kinova_assets",
]


class MujocoJacoBackend(CellBackend):
    """The Kinova Jaco in MuJoCo, executing moves, grabs, releases and undos physically.

    Args:
        layout: a :class:`~shared_autonomy.env.Layout` or the name or path of one.
        workspace: where the cell band sits in front of the arm.
        settings: simulation, control and grasping settings.
        on_frame: called with a rendered RGB frame every ``frame_period`` simulated
            seconds while the arm moves (``None``: no rendering during motion).
        frame_period: simulated seconds between frames passed to ``on_frame``.

    Raises:
        DependencyNotInstalled: the ``robot`` extra (mujoco, ruckig, dm-control) is missing.
        UnreachablePose: the start cell is out of the arm's reach with the hand pointing
            down (a later move to an unreachable point raises it too, naming the point).
    """

    def __init__(
        self,
        layout: Layout | str,
        workspace: Workspace | None = None,
        settings: JacoConfig | None = None,
        on_frame: Callable[[Frame], None] | None = None,
        frame_period: float = 0.25,
    ) -> None:
        super().__init__(layout)
        self.poses = CellPoses(self.layout, workspace or Workspace())
        self.poses.check_storage()
        choose_gl()
        self._mj = require("mujoco")
        require("ruckig")
        self.settings = settings or JacoConfig()
        self.spec = build_scene(self.poses, self.settings)
        self.model = self.spec.compile()
        self.data = self._mj.MjData(self.model)
        self.kinematics = ArmKinematics(
            self.model, GRIP_SITE, ARM_JOINTS, CLEARANCE_BODIES, self.settings.ik
        )
        self.limits = self.settings.limits()
        self._ids = SceneIds.of(self.model, len(self.layout.objects))
        self._grasp = WeldGrasp(self._mj, self.model, self.data, self._ids, self.settings)
        self._initial_objects = self.data.qpos.copy()
        self._paths: list[NDArray[np.float64]] = []
        self._target: Vector = np.zeros(3)
        self._renderer = OffscreenRenderer(self._mj, self.model)
        self.on_frame = on_frame
        self.frame_period = frame_period
        self._next_frame = 0.0
        self._q_ref = self._initial_pose()
        self._teleport(self._q_ref)

    # ------------------------------------------------------------------ queries

    @property
    def time(self) -> float:
        """Simulated time since construction, s."""
        return float(self.data.time)

    def joint_positions(self) -> Vector:
        """The arm's six joint angles now, rad."""
        return np.array(self.data.qpos[self._ids.arm_qpos], dtype=np.float64)

    def end_effector(self) -> Vector:
        """The grip point's position now, m."""
        return np.array(self.data.site_xpos[self._ids.site], dtype=np.float64)

    def object_positions(self) -> NDArray[np.float64]:
        """Centre of every object body now, ``(K, 3)``, m (read from MuJoCo's state)."""
        return np.array(self.data.xpos[self._ids.object_body], dtype=np.float64)

    def measured_object_cells(self) -> list[Cell]:
        """The cell every object body lies in now, from its simulated position."""
        return [self.poses.cell_of(p) for p in self.object_positions()]

    # ------------------------------------------------------------------ rendering

    def render(self, width: int | None = None, height: int | None = None) -> Frame:
        """An RGB frame ``(height, width, 3)`` of the scene from the overview camera.

        Raises:
            ConfigError: a size beyond the offscreen buffer, or no working OpenGL backend.
        """
        width = width or self.settings.image_width
        height = height or self.settings.image_height
        return self._renderer.frame(self.data, width, height, camera="overview")

    def close(self) -> None:
        """Free the renderer's GL context (the backend can render again later)."""
        self._renderer.close()

    # ------------------------------------------------------------------ hooks

    def _home(self) -> MoveOutcome:
        mj, data = self._mj, self.data
        for k in range(len(self.layout.objects)):
            self._grasp.detach(k)
            adr = self._ids.object_qpos[k]
            data.qpos[adr : adr + 7] = self._initial_objects[adr : adr + 7]
            dof = self._ids.object_dof[k]
            data.qvel[dof : dof + 6] = 0.0
        mj.mj_forward(self.model, data)
        start = self.data.time
        self._fingers(self.settings.finger_open)
        goal = self._solve(self._key_point(self.layout.start, False), self.layout.start)
        self._run(joint_trajectory(self._q_ref, goal, self.limits, self.settings.control_period))
        self._paths = []
        return self._outcome(Motion.HOME, self.layout.start, start)

    def _move(self, start: Cell, end: Cell, carrying: bool) -> MoveOutcome:
        began = self.data.time
        height = self._height(carrying)
        if start == end:
            waypoints = [(self._key_point(end, carrying), self.poses.angle(end[1]))]
        elif start[0] == end[0]:
            waypoints = self.poses.arc(start, end, height)
        else:
            angle = self.poses.angle(start[1])
            waypoints = self.poses.line(
                self._key_point(start, carrying), self._key_point(end, carrying), angle
            )
        path = self._follow(waypoints)
        self._paths.append(path)
        return self._outcome(Motion.MOVE, end, began)

    def _undo(self, start: Cell, end: Cell, carrying: bool) -> MoveOutcome:
        began = self.data.time
        path = self._paths.pop() if self._paths else None
        self._target = self._key_point(start, carrying)
        if path is None:
            goal = self._solve(self._target, start)
            self._run(
                joint_trajectory(self._q_ref, goal, self.limits, self.settings.control_period)
            )
        else:
            back = np.vstack([self._q_ref[None, :], path[::-1]])
            self._run(self._along(back))
        return self._outcome(Motion.UNDO, start, began)

    def _grab(self, cell: Cell, objects: dict[int, Spot]) -> MoveOutcome:
        """Grab ``objects`` at ``cell``; a grab that fails part-way (a weld that did not
        engage, a lift out of reach) lets go of what it welded and reopens the fingers before
        it raises, so the scene agrees with the books, which then leave the objects standing
        (the weld stayed on, and an undo carried the object away)."""
        began = self.data.time
        welded: list[int] = []
        try:
            for k, spot in objects.items():
                self._fingers(self.settings.finger_open)
                self._descend(cell, spot, carrying=False)
                self._fingers(self.settings.finger_closed)
                if not self._grasp.attach(k):
                    raise RobotLost(
                        f"grab at {list(cell)}: the fingers closed on nothing (object {k} is not "
                        f"within grasp_radius {self.settings.grasp_radius:g} m of the hand's "
                        "axis); it is left standing, and the episode stops here"
                    )
                welded.append(k)
                self._ascend(cell, spot, carrying=True)
        except BaseException:
            for k in welded:
                self._grasp.detach(k)
            self._fingers(self.settings.finger_open)
            raise
        return self._outcome(Motion.GRAB, cell, began, objects=tuple(objects))

    def _release(self, cell: Cell, objects: dict[int, Spot]) -> MoveOutcome:
        began = self.data.time
        for k, spot in objects.items():
            self._descend(cell, spot, carrying=True)
            self._grasp.detach(k)
            self._fingers(self.settings.finger_open)
            self._ascend(cell, spot, carrying=bool(set(self.carried) - set(objects)))
        return self._outcome(Motion.RELEASE, cell, began, objects=tuple(objects))

    # ------------------------------------------------------------------ O2 pieces

    def _descend(self, cell: Cell, spot: Spot, carrying: bool) -> None:
        high = self.poses.slot(cell, spot.index, self._height(carrying))
        low = self.poses.slot(cell, spot.index, self.poses.workspace.grasp_height)
        angle = self.poses.angle(cell[1])
        path = self.poses.line(self._target, high, angle) + self.poses.line(high, low, angle)[1:]
        self._follow(path)

    def _ascend(self, cell: Cell, spot: Spot, carrying: bool) -> None:
        low = self.poses.slot(cell, spot.index, self.poses.workspace.grasp_height)
        high = self.poses.slot(cell, spot.index, self._height(carrying))
        top = self._key_point(cell, carrying)
        angle = self.poses.angle(cell[1])
        self._follow(self.poses.line(low, high, angle) + self.poses.line(high, top, angle)[1:])

    # ------------------------------------------------------------------ planning, tracking

    def _height(self, carrying: bool) -> float:
        w = self.poses.workspace
        return w.carry_height if carrying else w.travel_height

    def _key_point(self, cell: Cell, carrying: bool) -> Vector:
        return self.poses.position(cell, self._height(carrying))

    def _initial_pose(self) -> Vector:
        """Joint angles holding the hand above the start cell, elbow up."""
        seed = np.array([0.0, math.pi, math.pi, 0.0, 0.0, 0.0])
        target = self._key_point(self.layout.start, False)
        solution = self.kinematics.solve(target, self.poses.approach(self.layout.start), seed)
        if not solution.valid:
            raise UnreachablePose(
                f"the start cell {list(self.layout.start)} of layout {self.layout.name!r} is out "
                f"of the Jaco's reach at {target.round(3).tolist()}; shrink Workspace.max_reach "
                "or raise Workspace.min_reach"
            )
        self._target = target
        return solution.q

    def _teleport(self, q: Vector) -> None:
        self.data.qpos[self._ids.arm_qpos] = q
        self.data.qpos[self._ids.finger_qpos] = self.settings.finger_open
        self.data.ctrl[self._ids.position_ctrl] = q
        self.data.ctrl[self._ids.velocity_ctrl] = 0.0
        self.data.ctrl[self._ids.finger_ctrl] = self.settings.finger_open
        self._mj.mj_forward(self.model, self.data)

    def _solve(self, position: Vector, cell: Cell) -> Vector:
        solution = self.kinematics.solve(position, self.poses.approach(cell), self._q_ref)
        if not solution.valid:
            raise UnreachablePose(
                f"no joint angles put the hand at {position.round(3).tolist()} (cell {list(cell)})"
                f" pointing down without touching the floor: best error "
                f"{solution.position_error * 1000:.1f} mm; move the band with Workspace"
            )
        self._target = position
        return solution.q

    def _follow(self, waypoints: list[tuple[Vector, float]]) -> NDArray[np.float64]:
        """IK every waypoint (each seeded by the previous), then track the joint path."""
        q = self._q_ref
        rows = [q]
        for point, angle in waypoints[1:] if len(waypoints) > 1 else waypoints:
            rotation = self.poses.approach_at(angle)
            solution = self.kinematics.solve(point, rotation, q, local_only=True)
            if not solution.valid:
                raise UnreachablePose(
                    f"no joint angles reach waypoint {point.round(3).tolist()} of the path "
                    f"(best error {solution.position_error * 1000:.1f} mm); move the band with "
                    "Workspace"
                )
            q = solution.q
            rows.append(q)
        self._target = waypoints[-1][0]
        path = np.array(rows)
        self._run(self._along(path))
        return path

    def _along(self, path: NDArray[np.float64]) -> SampledTrajectory:
        rate = self.settings.max_speed / self.poses.workspace.arc_step
        return path_trajectory(path, self.limits, self.settings.control_period, max_rate=rate)

    def _run(self, motion: SampledTrajectory) -> None:
        """Track ``motion`` with the servos, then settle on its last sample."""
        mj, model, data, n = self._mj, self.model, self.data, self.settings.substeps
        for q, qd in zip(motion.positions, motion.velocities, strict=True):
            data.ctrl[self._ids.position_ctrl] = q
            data.ctrl[self._ids.velocity_ctrl] = qd
            mj.mj_step(model, data, nstep=n)
            self._maybe_frame()
        self._q_ref = motion.positions[-1].copy()
        data.ctrl[self._ids.position_ctrl] = self._q_ref
        data.ctrl[self._ids.velocity_ctrl] = 0.0
        deadline = data.time + self.settings.settle_timeout
        while data.time < deadline:
            error = float(np.linalg.norm(data.site_xpos[self._ids.site] - self._target))
            if (
                error <= self.settings.settle_tolerance
                and np.abs(data.qvel[self._ids.arm_dofs]).max() < 0.01
            ):
                break
            mj.mj_step(model, data, nstep=n)
            self._maybe_frame()

    def _fingers(self, angle: float) -> None:
        """Move the fingers to ``angle`` over ``finger_time`` while the arm holds still."""
        mj, model, data, n = self._mj, self.model, self.data, self.settings.substeps
        start = float(data.ctrl[self._ids.finger_ctrl[0]])
        if abs(start - angle) < 1e-9:
            return
        ticks = max(1, round(self.settings.finger_time / self.settings.control_period))
        for i in range(1, ticks + 1):
            data.ctrl[self._ids.finger_ctrl] = start + (angle - start) * i / ticks
            mj.mj_step(model, data, nstep=n)
            self._maybe_frame()

    def _maybe_frame(self) -> None:
        if self.on_frame is not None and self.data.time >= self._next_frame:
            self.on_frame(self.render())
            self._next_frame = self.data.time + self.frame_period

    def _outcome(
        self, motion: Motion, target: Cell, began: float, objects: tuple[int, ...] = ()
    ) -> MoveOutcome:
        position = self.end_effector()
        error = float(np.linalg.norm(position - self._target))
        return MoveOutcome(
            motion=motion,
            target=target,
            cell=self.poses.cell_of(position),
            reached=error <= self.settings.reach_tolerance,
            error_mm=1000.0 * error,
            duration_s=float(self.data.time - began),
            objects=objects,
        )
