"""``shared-autonomy ros-arm``: a stand-in arm behind the ROS topics, for running the whole loop
without hardware (and what the tests drive).

:class:`ArmNode` executes each command of ``/shared_autonomy/command`` on a robot backend of
this package — the instant grid, or the simulated Kinova Jaco in MuJoCo — and reports on
``/shared_autonomy/arrived`` under the command's ``seq`` (``{"seq": 7, "ok": true}``): ``ok``
true when the call is done, false when the backend refused or failed it (an unreachable pose,
books that disagree with the study's, a grab that held nothing). The MuJoCo arm's
joint angles go out on ``/joint_states`` (``sensor_msgs/JointState``) after every call.

A real arm's adapter node does the same with the target pose of
``/shared_autonomy/target_pose`` (the README shows one for ``kinova-ros``).
"""

from __future__ import annotations

import logging
import sys
import threading
from collections.abc import Callable
from typing import Any

from shared_autonomy.errors import ConfigError, SharedAutonomyError
from shared_autonomy.robot.backend import RobotBackend

from .config import RosConfig
from .messages import Command, arrival_text, layout_identity, parse_command, seq_of
from .node import init_node, load_rospy

log = logging.getLogger(__name__)

Joints = Callable[[], tuple[tuple[str, ...], list[float]]]
"""Names and positions of the arm's joints now."""


def execute(robot: RobotBackend, command: Command) -> None:
    """Carry out one command on ``robot`` (raises what the backend raises if it cannot)."""
    if command.op == "home":
        if command.layout is not None and command.layout != layout_identity(robot.layout):
            name, _ = command.layout
            same = name == robot.layout.name
            raise ConfigError(
                f"the study plays layout {name!r}"
                + (" (another file of that name)" if same else "")
                + f", this arm {robot.layout.name!r}: start `ros-arm` with the study's "
                "layout (--study with the study's file, or --layout)"
            )
        robot.home()
    elif command.op == "move":
        robot.move(robot.cell if command.start is None else command.start, command.cell)
    elif command.op == "grab":
        robot.grab(command.cell)
    elif command.op == "release":
        robot.release(command.cell)
    else:
        robot.undo()


class ArmNode:
    """A robot backend behind the transport's topics.

    Args:
        robot: the backend that executes the commands.
        config: the topics.
        joints: where the arm's joint angles come from (``None``: no ``JointState``).
    """

    def __init__(
        self,
        robot: RobotBackend,
        config: RosConfig | None = None,
        joints: Joints | None = None,
        node: str = "shared_autonomy_arm",
    ) -> None:
        self.robot = robot
        self.config = config or RosConfig()
        self.joints = joints
        self.executed = 0
        rospy = load_rospy()
        init_node(node)
        from sensor_msgs.msg import JointState
        from std_msgs.msg import String

        self._rospy, self._text, self._joint_type = rospy, String, JointState
        c = self.config
        self._lock = threading.Lock()
        self._arrived = rospy.Publisher(c.topic("arrived"), String, queue_size=10, tcp_nodelay=True)
        self._states = (
            rospy.Publisher(c.joint_states_topic, JointState, queue_size=10, latch=True)
            if joints is not None
            else None
        )
        # The grid and MuJoCo arms work from the command's cells: no pose topic needed.
        self._commands = rospy.Subscriber(
            c.topic("command"), String, self._on_command, queue_size=10, tcp_nodelay=True
        )
        self._publish_joints()

    def _on_command(self, message: Any) -> None:
        ok = True
        with self._lock:
            try:
                command = parse_command(str(message.data))
                execute(self.robot, command)
                self.executed += 1
            except (SharedAutonomyError, ConfigError) as error:
                log.error("command %r refused: %s", message.data, error)
                # rospy takes over logging: its log file is not where a user looks.
                print(f"ros-arm: command {message.data!r} refused: {error}", file=sys.stderr)
                ok = False
        # Under the command's seq (a refused one's too, when it has one): the study takes an
        # answer only for the command it waits for.
        seq = seq_of(str(message.data))
        self._arrived.publish(self._text(arrival_text(-1 if seq is None else seq, ok)))
        self._publish_joints()

    def _publish_joints(self) -> None:
        if self._states is None or self.joints is None:
            return
        names, positions = self.joints()
        state = self._joint_type()
        state.header.stamp = self._rospy.Time.now()
        state.name = list(names)
        state.position = [float(p) for p in positions]
        self._states.publish(state)

    def close(self) -> None:
        """Stop listening."""
        self._commands.unregister()


def make_arm(backend: str, layout: str, config: RosConfig | None = None) -> ArmNode:
    """The stand-in arm ``backend`` (``grid`` or ``mujoco``) for ``layout``, on the topics."""
    from shared_autonomy.robot import make_backend

    robot = make_backend(backend, layout)
    joints: Joints | None = None
    if backend == "mujoco":
        from shared_autonomy.robot.scene import ARM_JOINTS

        def joints() -> tuple[tuple[str, ...], list[float]]:
            return ARM_JOINTS, [float(q) for q in robot.joint_positions()]  # type: ignore[attr-defined]

    return ArmNode(robot, config, joints)
