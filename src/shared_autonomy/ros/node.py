"""Finding ``rospy`` and joining the ROS graph: one node per process, a master that answers.

ROS 1 comes from the system's packages (Debian: ``ros-core python3-rospy python3-std-msgs
python3-sensor-msgs python3-geometry-msgs``), not from PyPI. :func:`load_rospy` imports it
from the virtual environment if it is there, else from Debian's ``dist-packages`` (or the
folder in ``SHARED_AUTONOMY_ROS_PATH``), appended *after* the environment's own packages so
that none of them is shadowed.
"""

from __future__ import annotations

import http.client
import importlib
import os
import sys
import threading
import time
import xmlrpc.client
from types import ModuleType
from typing import Any
from urllib.parse import urlparse

from shared_autonomy.errors import SharedAutonomyError

#: Where Debian installs ROS 1's Python packages.
DEBIAN_DIST_PACKAGES = "/usr/lib/python3/dist-packages"

INSTALL_HINT = (
    "ROS 1 is not installed: on Debian, `apt-get install ros-core python3-rospy "
    "python3-std-msgs python3-sensor-msgs python3-geometry-msgs` (or set "
    "SHARED_AUTONOMY_ROS_PATH to the folder holding rospy)"
)

_lock = threading.Lock()
_node: str | None = None


class RosNotInstalled(SharedAutonomyError, ImportError):
    """ROS 1's Python packages cannot be imported; the message says how to install them."""


class MasterUnavailable(SharedAutonomyError, ConnectionError):
    """The ROS master does not answer."""


def load_rospy() -> ModuleType:
    """The ``rospy`` module (its message packages then importable too), or
    :class:`RosNotInstalled` saying how to install ROS 1."""
    try:
        return importlib.import_module("rospy")
    except ImportError:
        pass
    folder = os.environ.get("SHARED_AUTONOMY_ROS_PATH", DEBIAN_DIST_PACKAGES)
    if os.path.isdir(folder) and folder not in sys.path:
        sys.path.append(folder)
    try:
        return importlib.import_module("rospy")
    except ImportError as error:
        raise RosNotInstalled(f"{INSTALL_HINT} ({error})") from None


def available() -> str | None:
    """``None`` if ROS 1 can be used here, else the reason it cannot (for skipping tests)."""
    try:
        load_rospy()
        for module in ("std_msgs.msg", "sensor_msgs.msg", "geometry_msgs.msg"):
            importlib.import_module(module)
    except ImportError as error:
        return str(error)
    return None


def master_uri() -> str:
    """``ROS_MASTER_URI`` (ROS's default ``http://localhost:11311/`` if unset)."""
    return os.environ.get("ROS_MASTER_URI", "http://localhost:11311/")


def init_node(name: str) -> str:
    """Join the graph as node ``name`` (once per process; later calls return the first name).

    With a master on this machine and neither ``ROS_IP`` nor ``ROS_HOSTNAME`` set, the node
    binds to 127.0.0.1 only. ROS's own signal handlers are not installed: the caller stops
    the node. Raises :class:`MasterUnavailable` if the master does not answer.
    """
    global _node, _master_pid
    with _lock:
        if _node is not None:
            return _node
        rospy = load_rospy()
        host = urlparse(master_uri()).hostname or ""
        local = host in ("localhost", "::1") or host.startswith("127.")
        if local and not (os.environ.get("ROS_IP") or os.environ.get("ROS_HOSTNAME")):
            os.environ["ROS_IP"] = "127.0.0.1"
        _master_pid = check_master(3.0)
        rospy.init_node(name, disable_signals=True, disable_rosout=True)
        _node = rospy.get_name()
        return _node


_master_pid: int | None = None
"""The process id of the master this process's node registered with (:func:`init_node`)."""


def check_registered_master(timeout_s: float = 1.0) -> None:
    """:func:`check_master` of the master this process's node registered with: refused when
    it does not answer, or when another (restarted) master answers in its place."""
    global _master_pid
    _master_pid = check_master(timeout_s, expected_pid=_master_pid)


def check_master(
    timeout_s: float = 1.0, uri: str | None = None, expected_pid: int | None = None
) -> int:
    """The process id of the master at ``uri`` (default ``ROS_MASTER_URI``); raise
    :class:`MasterUnavailable`, naming the URI and the fix, unless it answers within
    ``timeout_s`` — or, with ``expected_pid``, when another master answers there (the first
    was restarted: rospy does not register its nodes again, so no node that joins after can
    reach them)."""
    uri = uri or master_uri()
    try:
        proxy = xmlrpc.client.ServerProxy(uri, transport=_Transport(timeout_s))
        answer: Any = proxy.getPid("/shared_autonomy")
        code = answer[0]
    except (OSError, xmlrpc.client.Error) as error:
        raise MasterUnavailable(
            f"the ROS master at {uri} does not answer ({error}): start it (`roscore`, or "
            "`rosmaster --core`) or set ROS_MASTER_URI to where it runs"
        ) from None
    if code != 1:
        raise MasterUnavailable(f"the ROS master at {uri} answered with an error (code {code!r})")
    pid = int(answer[2])
    if expected_pid is not None and pid != expected_pid:
        raise MasterUnavailable(
            f"the ROS master at {uri} was restarted (pid {expected_pid}, now {pid}): this "
            "node is not registered with the new one; start it again (committed steps are kept)"
        )
    return pid


def wait_for_master(timeout_s: float, uri: str | None = None) -> None:
    """Return once the master at ``uri`` answers (one just started takes a moment), else raise
    :class:`MasterUnavailable` after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            check_master(0.5, uri)
            return
        except MasterUnavailable:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.05)


class _Transport(xmlrpc.client.Transport):
    """XML-RPC over HTTP with a time limit on the connection (ROS's own calls have none)."""

    def __init__(self, timeout_s: float) -> None:
        super().__init__()
        self.timeout_s = timeout_s

    def make_connection(self, host: Any) -> http.client.HTTPConnection:
        connection = super().make_connection(host)
        connection.timeout = self.timeout_s
        return connection


def shutdown(reason: str) -> None:
    """Leave the graph (the process's node stops publishing and subscribing)."""
    if _node is not None:
        load_rospy().signal_shutdown(reason)
