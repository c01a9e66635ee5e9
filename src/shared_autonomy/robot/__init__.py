"""Block VIII, robot control: the task-level decisions executed on a robot.

One protocol, :class:`RobotBackend`, and two implementations: :class:`GridBackend`, instant
and exact (the default for simulated studies), and
:class:`~shared_autonomy.robot.mujoco_jaco.MujocoJacoBackend`, a simulated Kinova Jaco arm in
MuJoCo (optional extra ``robot``: inverse kinematics, jerk-limited trajectories, tracking
control, rendering). The session calls ``move`` after each executed action, ``grab`` and
``release`` on the world's grab and unload events, and ``undo`` on an override:

>>> from shared_autonomy.env import Action, FellerBuncherEnv
>>> from shared_autonomy.robot import GridBackend, make_backend
>>> env = FellerBuncherEnv(layout="paper")
>>> _ = env.reset(seed=0)
>>> robot: RobotBackend = make_backend("grid", env.layout)
>>> robot.home().cell
(0, 0)
>>> _, _, _, _, info = env.step(Action.F)
>>> outcome = robot.move((0, 0), info["cell"])
>>> if info["grabbed"]:
...     _ = robot.grab(info["cell"])
>>> outcome.motion, outcome.cell, outcome.reached, robot.carried
(<Motion.MOVE: 'move'>, (1, 0), True, (1,))
>>> robot.undo().cell                           # override: "return to s"
(0, 0)

The package, one idea per module: ``backend`` (the protocol and shared books), ``grid``,
``poses`` (cells to Cartesian poses), ``ik``, ``trajectory``, and for the arm ``jaco_config``,
``scene`` (the MJCF), ``grasp`` (the weld), ``gl`` (offscreen OpenGL) and ``mujoco_jaco``
(the backend).

Cells map to Cartesian poses through :class:`~shared_autonomy.robot.poses.CellPoses`. A
backend that can draw its scene is a :class:`FrameSource` (``render(width, height)`` → RGB
array), for the console to show beside the cell view. The arm, with the extra installed::

    robot = make_backend("mujoco", "paper")     # builds the scene, arm above [0, 0]
    robot.home(); robot.move((0, 0), (1, 0)); robot.grab((1, 0))
    frame = robot.render()                      # (360, 480, 3) uint8
"""

from __future__ import annotations

from typing import Any

from shared_autonomy.env.layout import Layout
from shared_autonomy.errors import ConfigError
from shared_autonomy.robot.backend import (
    CellBackend,
    FrameSource,
    Motion,
    MoveOutcome,
    RobotBackend,
    Spot,
)
from shared_autonomy.robot.grid import GridBackend
from shared_autonomy.robot.poses import CellPoses, Workspace

BACKENDS = ("grid", "mujoco")
"""Names :func:`make_backend` accepts."""


def make_backend(name: str, layout: Layout | str, **settings: Any) -> RobotBackend:
    """The backend called ``name`` ("grid" or "mujoco") for ``layout``.

    Keyword settings go to the backend's constructor (for "mujoco": ``workspace``,
    ``settings``, ``on_frame``, ``frame_period``; see
    :class:`~shared_autonomy.robot.mujoco_jaco.MujocoJacoBackend`).

    Raises:
        ConfigError: unknown name, or settings given to "grid".
        DependencyNotInstalled: "mujoco" without the ``robot`` extra installed.
        UnreachablePose: "mujoco" with a start cell out of the arm's reach.
    """
    key = name.strip().lower()
    if key == "grid":
        if settings:
            raise ConfigError(
                f"backend 'grid' takes no settings, got {', '.join(sorted(settings))}"
            )
        return GridBackend(layout)
    if key == "mujoco":
        from shared_autonomy.robot.mujoco_jaco import MujocoJacoBackend

        return MujocoJacoBackend(layout, **settings)
    raise ConfigError(f"backend {name!r} is not one of: {', '.join(BACKENDS)}")


__all__ = [
    "BACKENDS",
    "CellBackend",
    "CellPoses",
    "FrameSource",
    "GridBackend",
    "Motion",
    "MoveOutcome",
    "RobotBackend",
    "Spot",
    "Workspace",
    "make_backend",
]
