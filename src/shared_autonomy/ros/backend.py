"""Block VIII over ROS: a robot backend whose arm listens on topics.

:class:`RosBackend` keeps the books of :class:`~shared_autonomy.robot.CellBackend` (what
is carried, where each object lies, what an undo reverses) and turns each call into two
messages — the target end-effector pose of the call's cell (``geometry_msgs/PoseStamped`` on
``/shared_autonomy/target_pose``, from :class:`~shared_autonomy.robot.poses.CellPoses`) and
the operation (``std_msgs/String`` JSON on ``/shared_autonomy/command``, see
:mod:`~shared_autonomy.ros.messages`) — then waits for the arm's answer on
``/shared_autonomy/arrived`` (``std_msgs/String`` JSON ``{"seq", "ok"}``, the command's
``seq``; an answer to another command is ignored): ``ok`` true when the motion is done, false
when it failed.

No arrival within :attr:`~shared_autonomy.ros.config.RosConfig.arrival_timeout_s`, or a
``False``, raises :class:`~shared_autonomy.errors.RobotLost`. The session executes a
proposal on the robot before the step is recorded, so the step under way is never recorded
as executed: the episode stops, committed steps stay, and the next ``serve`` replays the
half-written episode.

The arm side is :mod:`shared_autonomy.ros.arm` (``shared-autonomy ros-arm``), or for a real
Kinova Jaco-2 a small adapter node in front of ``kinova-ros`` (the README shows one).
"""

from __future__ import annotations

import secrets
import sys
import threading
import time
from typing import Any

from shared_autonomy.env.layout import Cell, Layout
from shared_autonomy.errors import ConfigError, RobotLost
from shared_autonomy.robot.backend import CellBackend, Motion, MoveOutcome, Spot, arrived
from shared_autonomy.robot.poses import CellPoses, Workspace

from .config import RosConfig
from .messages import (
    Pose,
    command_text,
    layout_identity,
    parse_arrival,
    pose_json,
    target_pose,
)
from .node import init_node, load_rospy


class RosBackend(CellBackend):
    """A :class:`~shared_autonomy.robot.RobotBackend` that drives an arm over ROS topics.

    Args:
        layout: the layout (or its name or path) the study runs.
        config: topics and time limits.
        workspace: where the cell band lies in the arm's base frame.
        node: the ROS node name to join as, if this process has not joined yet.
    """

    def __init__(
        self,
        layout: Layout | str,
        config: RosConfig | None = None,
        workspace: Workspace | None = None,
        node: str = "shared_autonomy_study",
    ) -> None:
        super().__init__(layout)
        self.config = config or RosConfig()
        self.poses = CellPoses(self.layout, workspace or Workspace())
        rospy = load_rospy()
        init_node(node)
        from geometry_msgs.msg import PoseStamped
        from std_msgs.msg import String

        self._rospy = rospy
        self._pose_type = PoseStamped
        self._text = String
        c = self.config
        self._pose_out = rospy.Publisher(c.topic("target_pose"), PoseStamped, queue_size=10)
        self._command_out = rospy.Publisher(c.topic("command"), String, queue_size=10)
        self._event = threading.Event()
        self._report = True
        self._arrived_in = rospy.Subscriber(
            c.topic("arrived"), String, self._on_arrived, queue_size=10, tcp_nodelay=True
        )
        # Commands are numbered from a random start, so that no two serves send the same seq:
        # a late answer to a serve's command that timed out is never the next serve's.
        self._seq = secrets.randbelow(2**30)
        self._awaited: int | None = None
        """The command whose arrival :meth:`_send` waits for (``None``: none)."""
        self._answer = threading.Lock()
        """Taken to set what is awaited and to match an answer against it, together."""
        self._connected = False
        self._undoing = False
        self._reversed: list[tuple[str, Pose]] = []

    def undo(self) -> MoveOutcome:
        """Return to the state before the last move: one ``undo`` command, the arm undoing
        that move's grabs and releases itself (as every backend's ``undo`` does)."""
        self._undoing, self._reversed = True, []
        try:
            return super().undo()
        finally:
            self._undoing = False

    # ------------------------------------------------------------------ the arm's side

    def _on_arrived(self, message: Any) -> None:
        """The arm's answer: taken only for the command awaited. A late one (of a command
        that timed out, maybe a study served before) was taken for the next command's, so
        every call after it returned one command early."""
        try:
            arrival = parse_arrival(str(message.data))
        except ConfigError as error:
            print(f"shared-autonomy: ignored an arrival: {error}", file=sys.stderr)
            return
        with self._answer:
            if arrival.seq != self._awaited:
                return
            self._awaited = None  # a duplicate answer satisfies nothing more
            self._report = arrival.ok
            self._event.set()

    def wait_for_arm(self, timeout_s: float | None = None) -> None:
        """Return once an arm listens to the commands and reports arrivals, else raise
        :class:`~shared_autonomy.errors.RobotLost` naming the topics."""
        limit = self.config.connect_timeout_s if timeout_s is None else timeout_s
        deadline = time.monotonic() + limit
        while time.monotonic() < deadline:
            # The pose topic is optional for an arm: the command carries the pose too.
            listening = self._command_out.get_num_connections() > 0
            if listening and self._arrived_in.get_num_connections() > 0:
                self._connected = True
                return
            time.sleep(0.01)
        c = self.config
        raise RobotLost(
            f"no arm listens on {c.topic('command')} and reports on {c.topic('arrived')} "
            f"after {limit:g} s: start `shared-autonomy ros-arm` (or the arm's adapter node) "
            "on the same ROS master"
        )

    def _send(
        self, motion: Motion, cell: Cell, start: Cell | None, carrying: bool, spot: int = 0
    ) -> MoveOutcome:
        if not self._connected:
            self.wait_for_arm()
        rospy = self._rospy
        self._seq += 1
        op = motion.value
        position, orientation = target_pose(self.poses, op, cell, carrying, spot)
        pose = self._pose_type()
        pose.header.stamp = rospy.Time.now()
        pose.header.frame_id = self.config.frame_id
        pose.header.seq = self._seq
        pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = (
            float(v) for v in position
        )
        o = pose.pose.orientation
        o.x, o.y, o.z, o.w = orientation
        reverse = tuple(self._reversed) if motion is Motion.UNDO else ()
        at = pose_json(self.config.frame_id, position, orientation)
        # A home (each episode's first command) names the study's layout: an arm that plays
        # another one refuses it before the episode's first move.
        layout = layout_identity(self.layout) if motion is Motion.HOME else None
        text = command_text(self._seq, op, cell, start, carrying, at, reverse, layout)
        with self._answer:
            self._event.clear()
            self._awaited = self._seq
        began = time.monotonic()
        self._pose_out.publish(pose)
        self._command_out.publish(self._text(text))
        timeout = self.config.arrival_timeout_s
        if not self._event.wait(timeout):
            with self._answer:
                self._awaited = None
            self._connected = False
            raise RobotLost(
                f"the arm did not report arrival on {self.config.topic('arrived')} within "
                f"{timeout:g} s of command {self._seq} ({op} to {list(cell)}): the episode "
                "stops here, its step under way not recorded; check the arm, then serve again "
                "to resume"
            )
        if not self._report:
            raise RobotLost(
                f"the arm reported that command {self._seq} ({op} to {list(cell)}) failed: "
                "the episode stops here, its step under way not recorded (the arm's own output "
                "says why; `ros-arm` must play the study's layout: its --layout or --study)"
            )
        return arrived(motion, cell, time.monotonic() - began)

    def close(self) -> None:
        """Leave the arm's topics."""
        for endpoint in (self._pose_out, self._command_out, self._arrived_in):
            endpoint.unregister()

    # ------------------------------------------------------------------ hooks

    def _home(self) -> MoveOutcome:
        return self._send(Motion.HOME, self.layout.start, None, False)

    def _move(self, start: Cell, end: Cell, carrying: bool) -> MoveOutcome:
        return self._send(Motion.MOVE, end, start, carrying)

    def _undo(self, start: Cell, end: Cell, carrying: bool) -> MoveOutcome:
        return self._send(Motion.UNDO, start, end, carrying)

    # A grab or release goes to the object's spot in the cell (the first object's, where a
    # hand of several moves them together): the second object stored was released on the
    # first, at the cell's key point, where the books and the simulated arm put it beside.

    def _grab(self, cell: Cell, objects: dict[int, Spot]) -> MoveOutcome:
        spot = _first_spot(objects)
        if self._undoing:  # part of the undo command the arm is about to get
            self._reversal("grab", cell, spot)
            return arrived(Motion.GRAB, cell)
        return self._send(Motion.GRAB, cell, None, False, spot)

    def _release(self, cell: Cell, objects: dict[int, Spot]) -> MoveOutcome:
        spot = _first_spot(objects)
        if self._undoing:
            self._reversal("release", cell, spot)
            return arrived(Motion.RELEASE, cell)
        return self._send(Motion.RELEASE, cell, None, True, spot)

    def _reversal(self, op: str, cell: Cell, spot: int) -> None:
        position, orientation = target_pose(self.poses, op, cell, op == "release", spot)
        self._reversed.append((op, pose_json(self.config.frame_id, position, orientation)))


def _first_spot(objects: dict[int, Spot]) -> int:
    return next(iter(objects.values())).index if objects else 0
