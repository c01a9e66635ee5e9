"""The ROS transport's settings: the controller's button mapping, the topics and the time limits.

A study file's ``[ros]`` section sets any field (the defaults are the standard ``joy`` layout
of an Xbox-style pad, the same as the console's gamepad)::

    [ros]
    button_good = 0                   # A
    button_bad = 1                    # B
    button_override = 2               # X
    button_continue = 3               # Y
    dpad_axes = [6, 7]                # horizontal (+1 = Left), vertical (+1 = Forward)
    dpad_buttons = [11, 12, 13, 14]   # Left, Right, Forward, Back, on pads that report buttons
    arrival_timeout_s = 30.0          # an arm that does not report arrival stops the episode

>>> config = RosConfig()
>>> config.topic("proposal"), config.joy_topic
('/shared_autonomy/proposal', '/joy')
>>> try:
...     RosConfig(button_good=1)
... except ConfigError as error:
...     print(error)
[ros] buttons button_good and button_bad are both 1: give each button its own index
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

from shared_autonomy.errors import ConfigError

#: The transport's own topics, under :attr:`RosConfig.namespace`.
TOPICS = ("target_pose", "command", "arrived", "feedback", "proposal")

_NAME = re.compile(r"^/?[A-Za-z][A-Za-z0-9_]*(/[A-Za-z][A-Za-z0-9_]*)*$")


@dataclass(frozen=True)
class RosConfig:
    """How the person's controller and the arm reach the study over ROS 1."""

    button_good: int = 0
    """``sensor_msgs/Joy`` button index of Good (A)."""
    button_bad: int = 1
    """Button index of Bad (B); then Override or Continue, as on the console."""
    button_override: int = 2
    """Button index of Override (X)."""
    button_continue: int = 3
    """Button index of Continue, no input (Y)."""
    dpad_axes: tuple[int, int] = (6, 7)
    """Axis indices of the D-pad as ``joy`` reports it: horizontal (+1 = Left, −1 = Right),
    vertical (+1 = Forward, −1 = Back)."""
    dpad_buttons: tuple[int, int, int, int] = (11, 12, 13, 14)
    """Button indices of Left, Right, Forward, Back on pads that report the D-pad as buttons."""
    axis_threshold: float = 0.5
    """A D-pad axis counts as pressed beyond this magnitude."""
    joy_topic: str = "/joy"
    """Where the controller's ``sensor_msgs/Joy`` messages arrive."""
    namespace: str = "/shared_autonomy"
    """Prefix of the transport's own topics (:data:`TOPICS`)."""
    joint_states_topic: str = "/joint_states"
    """Where the stand-in MuJoCo arm publishes its ``sensor_msgs/JointState``."""
    frame_id: str = "base_link"
    """Frame of the target poses: the arm's base, z up, x towards the band's heading (the
    :class:`~shared_autonomy.robot.poses.Workspace` frame; kinova-ros calls it
    ``j2n6s300_link_base``)."""
    arrival_timeout_s: float = 30.0
    """Seconds the study waits for the arm to report arrival before it stops the episode."""
    connect_timeout_s: float = 10.0
    """Seconds the study waits for an arm to listen before its first command."""
    master_check_s: float = 1.0
    """How often the study checks that the ROS master still answers, s."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "dpad_axes", _indices("dpad_axes", self.dpad_axes, 2))
        object.__setattr__(self, "dpad_buttons", _indices("dpad_buttons", self.dpad_buttons, 4))
        buttons = {name: getattr(self, name) for name in _BUTTON_FIELDS}
        for name, value in buttons.items():
            _index(name, value)
        seen: dict[int, str] = {}
        named = [*buttons.items()]
        named += [(f"dpad_buttons[{k}]", v) for k, v in enumerate(self.dpad_buttons)]
        for name, value in named:
            if value in seen:
                raise ConfigError(
                    f"[ros] buttons {seen[value]} and {name} are both {value}: give each button "
                    "its own index"
                )
            seen[value] = name
        if self.dpad_axes[0] == self.dpad_axes[1]:
            raise ConfigError(f"[ros] field 'dpad_axes' = {list(self.dpad_axes)} repeats an axis")
        _number("axis_threshold", self.axis_threshold, upper=1.0)
        for name in ("arrival_timeout_s", "connect_timeout_s", "master_check_s"):
            _number(name, getattr(self, name))
        for name in ("joy_topic", "namespace", "joint_states_topic"):
            value = getattr(self, name)
            if not isinstance(value, str) or not _NAME.match(value):
                raise ConfigError(
                    f"[ros] field {name!r} = {value!r} is not a ROS name: use letters, digits "
                    "and '_' in '/'-separated parts, e.g. '/joy'"
                )
        if not isinstance(self.frame_id, str) or not self.frame_id.strip():
            raise ConfigError(f"[ros] field 'frame_id' = {self.frame_id!r}: name a frame")

    def topic(self, name: str) -> str:
        """The full name of one of the transport's :data:`TOPICS`."""
        if name not in TOPICS:
            raise ConfigError(f"topic {name!r} is not one of: {', '.join(TOPICS)}")
        return f"{self.namespace.rstrip('/')}/{name}"


_BUTTON_FIELDS = ("button_good", "button_bad", "button_override", "button_continue")


def _index(name: str, value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value < 128:
        raise ConfigError(f"[ros] field {name!r} = {value!r} must be an index 0..127")
    return value


def _indices(name: str, value: object, length: int) -> tuple[int, ...]:
    if not isinstance(value, tuple | list) or len(value) != length:
        raise ConfigError(f"[ros] field {name!r} = {value!r} must be a list of {length} indices")
    return tuple(_index(f"{name}[{k}]", v) for k, v in enumerate(value))


_LONGEST_S = 86_400.0 * 365
"""A year: the longest wait a time setting may ask (Python's own limit, ``threading
.TIMEOUT_MAX``, is some 292 years, past which a sleep or a wait raises)."""


def _number(name: str, value: object, upper: float = _LONGEST_S) -> None:
    number = float(value) if isinstance(value, int | float) and not isinstance(value, bool) else 0.0
    if not (0 < number <= upper and math.isfinite(number)):
        bound = (
            " and at most 31536000 s (a year)" if upper == _LONGEST_S else f" and at most {upper:g}"
        )
        raise ConfigError(f"[ros] field {name!r} = {value!r} must be a number above 0{bound}")


__all__ = ["TOPICS", "RosConfig"]
