"""What goes over the topics, as plain values: commands to the arm, target poses, proposals.

The transport's messages are standard ones (``std_msgs/String`` carrying JSON,
``geometry_msgs/PoseStamped``), so that a ROS 2 transport can carry the same content; this
module makes and reads their content without importing ROS.

>>> text = command_text(7, "move", (1, 0), start=(0, 0), carrying=False)
>>> parse_command(text)
Command(seq=7, op='move', cell=(1, 0), start=(0, 0), carrying=False, layout=None)
>>> parse_arrival(arrival_text(7, True))   # the arm's answer names the command it answers
Arrival(seq=7, ok=True)
>>> from shared_autonomy.robot.poses import CellPoses
>>> from shared_autonomy.env import load_layout
>>> position, orientation = target_pose(CellPoses(load_layout("paper")), "grab", (1, 0), False)
>>> position.round(3).tolist(), [round(q, 3) for q in orientation]
([0.368, -0.187, 0.06], [0.972, -0.233, 0.0, 0.0])
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shared_autonomy.env.layout import Cell, Layout
from shared_autonomy.errors import ConfigError
from shared_autonomy.robot.poses import CellPoses

#: The operations of ``/shared_autonomy/command`` (the :class:`~shared_autonomy.robot.RobotBackend`
#: calls): ``cell`` is where the call ends, ``start`` where a move or undo begins.
OPERATIONS = ("home", "move", "grab", "release", "undo")


@dataclass(frozen=True)
class Command:
    """One call of the robot backend, as sent to the arm."""

    seq: int
    """Counts the commands of one study process, from 1."""
    op: str
    cell: Cell
    start: Cell | None = None
    carrying: bool = False
    """The hand carries objects during the motion (a move or undo travels at carry height)."""
    layout: tuple[str, str] | None = None
    """On ``home``: the study's layout, ``(name, sha256)`` (:func:`layout_identity`), which an
    arm playing another layout refuses before the episode's first move."""


def layout_identity(layout: Layout) -> tuple[str, str]:
    """A layout's name and the sha256 of its contents (what a study's settings keep)."""
    return layout.name, hashlib.sha256(repr(layout).encode()).hexdigest()


Pose = dict[str, Any]
"""A pose as JSON: ``{"frame_id", "position": [x, y, z], "orientation": [x, y, z, w]}``."""


def command_text(
    seq: int,
    op: str,
    cell: Cell,
    start: Cell | None = None,
    carrying: bool = False,
    pose: Pose | None = None,
    reverse: tuple[tuple[str, Pose], ...] = (),
    layout: tuple[str, str] | None = None,
) -> str:
    """The JSON of one command (``std_msgs/String`` on ``/shared_autonomy/command``).

    ``pose`` is where the call's last motion ends (the same as ``/shared_autonomy/target_pose``,
    carried here too so that an adapter needs one topic and no ordering between two);
    ``reverse`` lists, for an ``undo``, the grabs and releases it takes back, in order, each
    as the operation that reverses it and the pose it is done at (a grab is reversed by a
    ``release`` at the cell's grasp height)."""
    if op not in OPERATIONS:
        raise ConfigError(f"operation {op!r} is not one of: {', '.join(OPERATIONS)}")
    data: dict[str, Any] = {"seq": int(seq), "op": op, "cell": [int(cell[0]), int(cell[1])]}
    if start is not None:
        data["start"] = [int(start[0]), int(start[1])]
    data["carrying"] = bool(carrying)
    if pose is not None:
        data["pose"] = pose
    if reverse:
        data["reverse"] = [{"op": name, "pose": at} for name, at in reverse]
    if layout is not None:
        data["layout"] = {"name": layout[0], "sha256": layout[1]}
    return json.dumps(data, separators=(",", ":"))


def pose_json(
    frame_id: str,
    position: NDArray[np.float64],
    orientation: tuple[float, float, float, float],
) -> Pose:
    """A pose as the command's JSON carries it."""
    return {
        "frame_id": frame_id,
        "position": [round(float(v), 6) for v in position],
        "orientation": [round(float(v), 9) for v in orientation],
    }


@dataclass(frozen=True)
class Arrival:
    """The arm's answer to command ``seq``: done (``ok``), or refused or failed."""

    seq: int
    ok: bool


def arrival_text(seq: int, ok: bool) -> str:
    """The JSON of ``/shared_autonomy/arrived``: ``{"seq": …, "ok": …}``. The ``seq`` is the
    command's: a late answer to an earlier command (one that timed out, of a study served
    before) is then not taken for the answer to the one awaited."""
    return json.dumps({"seq": int(seq), "ok": bool(ok)}, separators=(",", ":"))


def parse_arrival(text: str) -> Arrival:
    """An arrival message's content.

    Raises:
        ConfigError: not a JSON object with an integer ``seq`` and a boolean ``ok``.
    """
    try:
        data = json.loads(text)
    except ValueError:
        raise ConfigError(f"arrival {text[:80]!r} is not JSON") from None
    if not isinstance(data, dict) or not isinstance(data.get("ok"), bool):
        raise ConfigError(
            f'arrival {text[:80]!r} must be an object {{"seq": <the command\'s>, "ok": true|false}}'
        )
    return Arrival(_integer(data, "seq"), data["ok"])


def seq_of(text: str) -> int | None:
    """The ``seq`` of a command's JSON, if it has one, however malformed the rest: a refused
    command is answered under its own ``seq``."""
    try:
        data = json.loads(text)
    except ValueError:
        return None
    seq = data.get("seq") if isinstance(data, dict) else None
    return seq if isinstance(seq, int) and not isinstance(seq, bool) else None


def parse_command(text: str) -> Command:
    """The command in ``text``; a malformed one raises :class:`ConfigError` saying what is wrong."""
    try:
        data = json.loads(text)
    except ValueError:
        raise ConfigError(f"command {text[:80]!r} is not JSON") from None
    if not isinstance(data, dict) or data.get("op") not in OPERATIONS:
        raise ConfigError(
            f"command {text[:80]!r}: field 'op' must be one of {', '.join(OPERATIONS)}"
        )
    return Command(
        seq=_integer(data, "seq"),
        op=str(data["op"]),
        cell=_cell(data, "cell"),
        start=_cell(data, "start") if data.get("start") is not None else None,
        carrying=bool(data.get("carrying", False)),
        layout=_layout(data),
    )


def _layout(data: dict[str, Any]) -> tuple[str, str] | None:
    value = data.get("layout")
    if value is None:
        return None
    if not (
        isinstance(value, dict)
        and isinstance(value.get("name"), str)
        and isinstance(value.get("sha256"), str)
    ):
        raise ConfigError(f"command field 'layout' = {value!r} must be {{name, sha256}}")
    return value["name"], value["sha256"]


def _integer(data: dict[str, Any], key: str) -> int:
    value = data.get(key)
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(f"command field {key!r} = {value!r} must be an integer")
    return value


def _cell(data: dict[str, Any], key: str) -> Cell:
    value = data.get(key)
    ok = isinstance(value, list) and len(value) == 2
    if not ok or not all(isinstance(v, int) and not isinstance(v, bool) for v in value):  # type: ignore[union-attr]
        raise ConfigError(f"command field {key!r} = {value!r} must be a cell [r, θ] of integers")
    return (int(value[0]), int(value[1]))  # type: ignore[index]


def target_pose(
    poses: CellPoses, op: str, cell: Cell, carrying: bool, spot: int = 0
) -> tuple[NDArray[np.float64], tuple[float, float, float, float]]:
    """Where the end-effector is sent for ``op`` ending at ``cell``: for a grab or release,
    the object's spot ``spot`` of the cell (spot 0 its key point; objects released into one
    cell take its spots in turn, :meth:`~shared_autonomy.robot.poses.CellPoses.slot`) at grasp
    height; otherwise the key point at carry or travel height; hand pointing down; the
    orientation as a quaternion ``(x, y, z, w)``."""
    workspace = poses.workspace
    if op in ("grab", "release"):
        return poses.slot(cell, spot, workspace.grasp_height), quaternion(poses.approach(cell))
    height = workspace.carry_height if carrying else workspace.travel_height
    return poses.position(cell, height), quaternion(poses.approach(cell))


def quaternion(rotation: NDArray[np.float64]) -> tuple[float, float, float, float]:
    """The unit quaternion ``(x, y, z, w)`` of a rotation matrix (Shepperd's method)."""
    m = np.asarray(rotation, dtype=np.float64)
    trace = float(m[0, 0] + m[1, 1] + m[2, 2])
    if trace > 0:
        s = 2.0 * math.sqrt(1.0 + trace)
        q = ((m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4)
    elif m[0, 0] >= m[1, 1] and m[0, 0] >= m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = (s / 4, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s)
    elif m[1, 1] >= m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = ((m[0, 1] + m[1, 0]) / s, s / 4, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = ((m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, s / 4, (m[1, 0] - m[0, 1]) / s)
    x, y, z, w = (float(v) for v in q)
    if w < 0:  # one sign for one rotation
        x, y, z, w = -x, -y, -z, -w
    return (x, y, z, w)


def proposal_text(snapshot: dict[str, Any]) -> str:
    """The JSON of ``/shared_autonomy/proposal``: what a display beside the person shows, the
    participant's blinded view of the console's full ``snapshot``
    (:func:`~shared_autonomy.console.page_state.blinded`, as the participant's page): the
    phase and message, the episode, the open prompt (its moment, the proposed action, what it
    allows) and the world; the prior and, when SHFT is live, the posterior only where the
    study's ``[procedure] bars`` shows them; never the experiment's name or its LH step."""
    from shared_autonomy.console.page_state import blinded

    view = blinded(snapshot)
    prompt = view["prompt"]
    data = {
        "version": view["version"],
        "phase": view["phase"],
        "message": view["message"],
        "episode": view["episode"],
        "paused": view["paused"],
        "prompt": prompt,
        "proposal": view["proposal"],
        "prior": None if prompt is None else prompt.get("prior"),
        "posterior": None if prompt is None or not prompt.get("shft") else prompt.get("probs"),
        "world": view["world"],
    }
    return json.dumps(data, separators=(",", ":"))
