"""Helpers of the ROS tests: a master on a free loopback port, the stand-in arm, a scripted
participant pressing the controller's buttons on /joy, and its in-process twin."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, ClassVar

from shared_autonomy.channels import Prompt, Signals
from shared_autonomy.console.page_state import prompt_state, prompt_world
from shared_autonomy.console.protocol import DIRECTIONS, compose
from shared_autonomy.operators.base import EpisodeStart
from shared_autonomy.ros.node import available, wait_for_master

REASON = available()
"""Why ROS 1 cannot be used here (``None``: it can)."""

DELTAS = {0: (0, 1), 1: (0, -1), 2: (1, 0), 3: (-1, 0)}  # L, R, F, B on (r, θ)
ANSWERS = {1: 6, 2: 5, 3: 6, 4: 5, 5: 6}
CLI = [sys.executable, "-m", "shared_autonomy"]


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def ros_env(uri: str) -> dict[str, str]:
    return {**os.environ, "ROS_MASTER_URI": uri, "ROS_IP": "127.0.0.1", "PYTHONUNBUFFERED": "1"}


class Master:
    """``rosmaster --core`` on a free port of 127.0.0.1, until :meth:`stop`."""

    def __init__(self, log: Path, port: int | None = None) -> None:
        self.port = free_port() if port is None else port
        self.uri = f"http://127.0.0.1:{self.port}/"
        self.env = ros_env(self.uri)
        self._log = log.open("w")
        self.process = subprocess.Popen(
            ["rosmaster", "--core", "-p", str(self.port)],
            env=self.env,
            stdout=self._log,
            stderr=subprocess.STDOUT,
        )
        try:
            wait_for_master(20.0, self.uri)
        except ConnectionError:
            self.stop()
            raise

    def stop(self) -> None:
        self.process.terminate()
        try:
            self.process.wait(10)
        except subprocess.TimeoutExpired:
            self.process.kill()
        self._log.close()


class Process:
    """A ``shared-autonomy`` subcommand in the background, its output read line by line."""

    def __init__(self, args: list[str], env: dict[str, str], cwd: Path | None = None) -> None:
        self.process = subprocess.Popen(
            [*CLI, *args],
            env=env,
            cwd=cwd,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.process.stdout is not None
        for line in self.process.stdout:
            self.lines.append(line.rstrip())

    def wait_for(self, prefix: str, timeout: float = 60.0) -> str:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for line in list(self.lines):
                if line.startswith(prefix):
                    return line
            if self.process.poll() is not None:
                time.sleep(0.2)  # the reader catches up with what the process printed
                found = [line for line in self.lines if line.startswith(prefix)]
                if found:
                    return found[0]
                raise AssertionError(f"exited {self.process.returncode}: {self.lines}")
            time.sleep(0.02)
        raise AssertionError(f"no line starting {prefix!r} in {timeout} s: {self.lines}")

    def wait(self, timeout: float = 60.0) -> int:
        try:
            code = self.process.wait(timeout)
        except subprocess.TimeoutExpired:
            raise AssertionError(
                f"still running {timeout} s later; it printed: {self.lines}"
            ) from None
        self._reader.join(5)
        return code

    def stop(self) -> None:
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(15)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(5)


def start_arm(env: dict[str, str], study: Path, backend: str = "grid") -> Process:
    arm = Process(["ros-arm", "--backend", backend, "--study", str(study)], env)
    arm.wait_for("ros-arm: ", timeout=120)
    return arm


def write_study(path: Path, policy_file: str, experiments: tuple[str, ...], **ros: Any) -> Path:
    lines = [
        "[study]",
        'name = "ros-test"',
        'layout = "lab"',
        f'policy = "{policy_file}"',
        f"experiments = {json.dumps(list(experiments))}",
        "participants = 1",
        f"episodes = {ros.pop('episodes', 1)}",
        "[ros]",
        *(f"{key} = {json.dumps(value)}" for key, value in ros.items()),
    ]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


# --------------------------------------------------------------------------- the participant


def heading(world: dict[str, Any]) -> tuple[int, int]:
    """Where the scripted person wants the hand next: the first object still standing, or
    storage when the hand is full or nothing is left."""
    if world["carried"] >= world["capacity"] or not world["remaining"]:
        return tuple(world["storage"])  # type: ignore[return-value]
    return tuple(world["remaining"][0])  # type: ignore[return-value]


def closer(world: dict[str, Any], action: int) -> bool:
    (r, theta), (gr, gt) = world["cell"], heading(world)
    dr, dt = DELTAS[action]
    return abs(r + dr - gr) + abs(theta + dt - gt) < abs(r - gr) + abs(theta - gt)


def decide(view: dict[str, Any]) -> list[str]:
    """The scripted person: Good for a step towards its object, else Override (Bad where
    nothing is left to override); its own step towards the object where a direct action is
    open, else Continue."""
    prompt, world = view["prompt"], view["world"]
    if prompt["moment"] == "proposal":
        if closer(world, prompt["proposal"]):
            return ["Good"]
        return ["Override"] if prompt["allowed"]["override"] else ["Bad"]
    if prompt["allowed"]["direct"]:
        for action in range(4):
            open_ = world["mask"][action] and action not in prompt["overridden"]
            if open_ and closer(world, action):
                return [DIRECTIONS[action]]
    return ["Continue"]


class PressOperator:
    """The scripted person answering in-process: the same view, the same presses, composed
    the way the console composes them (the reference the ROS path must equal)."""

    def __init__(self, choose: Callable[[dict[str, Any]], list[str]] = decide) -> None:
        self.choose = choose

    def begin_episode(self, start: EpisodeStart) -> None:
        pass

    def end_episode(self, success: bool) -> None:
        pass

    def respond(self, prompt: Prompt) -> Signals:
        view = {"prompt": prompt_state(prompt, 0), "world": prompt_world(prompt)}
        (name,) = self.choose(view)  # one press answers
        return compose(name, prompt.moment, prompt.allowed.rating)


class JoyParticipant:
    """The scripted person at a controller on ``/joy``, watching ``/shared_autonomy/proposal``
    (uses this process's ROS node)."""

    BUTTONS: ClassVar = {"Good": 0, "Bad": 1, "Override": 2, "Continue": 3}
    AXES: ClassVar = {"Left": (6, 1.0), "Right": (6, -1.0), "Forward": (7, 1.0), "Back": (7, -1.0)}

    def __init__(self) -> None:
        import rospy
        from sensor_msgs.msg import Joy
        from std_msgs.msg import String

        self._joy_type = Joy
        self.latest: dict[str, Any] | None = None
        self.feedback: list[str] = []
        self.changed = threading.Condition()
        proposal, feedback = "/shared_autonomy/proposal", "/shared_autonomy/feedback"
        self._subs = [
            rospy.Subscriber(proposal, String, self._on_proposal, tcp_nodelay=True),
            rospy.Subscriber(feedback, String, self._on_feedback),
        ]
        self.joy = rospy.Publisher("/joy", Joy, queue_size=100, tcp_nodelay=True)
        self.presses = 0

    def _on_proposal(self, message: Any) -> None:
        with self.changed:
            self.latest = json.loads(message.data)
            self.changed.notify_all()

    def _on_feedback(self, message: Any) -> None:
        with self.changed:
            self.feedback.append(str(message.data))
            self.changed.notify_all()

    def forget(self) -> None:
        """Drop the last state seen (a console that stopped)."""
        with self.changed:
            self.latest = None

    def connected(self, timeout: float = 20.0) -> None:
        deadline = time.monotonic() + timeout
        while self.joy.get_num_connections() == 0 or self.latest is None:
            assert time.monotonic() < deadline, "the study's node did not connect to /joy"
            time.sleep(0.02)

    def press(self, name: str) -> None:
        buttons, axes = [0] * 15, [0.0] * 8
        if name in self.BUTTONS:
            buttons[self.BUTTONS[name]] = 1
        else:
            index, value = self.AXES[name]
            axes[index] = value
        self.joy.publish(self._joy_type(buttons=buttons, axes=axes))
        self.joy.publish(self._joy_type(buttons=[0] * 15, axes=[0.0] * 8))  # released
        self.presses += 1

    def wait(self, test: Callable[[dict[str, Any]], bool], timeout: float = 30.0) -> dict[str, Any]:
        with self.changed:
            ok = self.changed.wait_for(
                lambda: self.latest is not None and test(self.latest), timeout
            )
            assert ok, f"timed out; last state {self.latest}"
            assert self.latest is not None
            return self.latest

    def next_prompt(self, old: int | None, timeout: float = 30.0) -> dict[str, Any]:
        """The state once a prompt other than ``old`` is open, or the console waits for
        something other than the controller (questionnaire, done, error)."""
        return self.wait(
            lambda s: (
                (s["prompt"] is not None and s["prompt"]["id"] != old)
                or s["phase"] in ("questionnaire", "report", "done", "error", "closed")
            ),
            timeout,
        )

    def answer(self, state: dict[str, Any]) -> None:
        for name in decide({"prompt": state["prompt"], "world": state["world"]}):
            self.press(name)

    def close(self) -> None:
        for sub in self._subs:
            sub.unregister()
        self.joy.unregister()


def api_state(url: str) -> dict[str, Any]:
    """``GET /api/state`` of the console at ``url`` (the printed URL, token included)."""
    import httpx

    api = url.replace("/?token=", "/api/state?token=")
    data: dict[str, Any] = httpx.get(api, timeout=10).json()
    return data


def answer_questionnaire(url: str, scores: list[int]) -> None:
    """Answer the open questionnaire the way the console page does: over its WebSocket."""
    from websockets.sync.client import connect

    base, token = url.split("/?token=")
    run = api_state(url)["questionnaire"]["run"]
    socket_url = base.replace("http://", "ws://") + f"/ws?token={token}"
    with connect(socket_url, origin=base, open_timeout=10) as socket:  # type: ignore[arg-type]
        socket.send(json.dumps({"type": "hello", "client": "ros-test-questionnaire"}))
        socket.send(json.dumps({"type": "questionnaire", "run": run, "scores": scores}))
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            message = json.loads(socket.recv(timeout=20))
            assert message.get("type") != "refused", message
            if message.get("type") == "accepted" and message["request"] == "questionnaire":
                return
    raise AssertionError("the questionnaire was not accepted")
