"""A decision's round trip over ROS 1 (a press on ``/joy`` → the next proposal published),
beside the same round trip inside the console's process.

Setup, all on 127.0.0.1: ``rosmaster`` on a free port; ``shared-autonomy ros-arm --backend grid``
(the stand-in arm); ``shared-autonomy serve --transport ros`` on the default study's ``paper``
layout and shipped π0, EXP-5 (SHFT live: the most work per decision; 200 episodes, more than the
presses ever reach), in its own process with a fresh database (every step committed as a person's
is). This process is the participant: it watches ``/shared_autonomy/proposal`` and answers each
prompt by publishing ``sensor_msgs/Joy`` (Good, or Override; Continue at a direct window). A round
trip is the time from publishing the press that answers a prompt to receiving the next prompt, which
includes the robot's move over ``/shared_autonomy/command`` → ``arrived``, the step's commit, the
next decision and its publication. Answers that end an episode (the long-horizon update follows) are
not counted.

Beside it, the same study and answers in this process through the console's operator
(``WebOperator.press`` → the next prompt's snapshot, the in-process grid robot): the part
of the round trip that is not the transport.

Target (issue 18): ROS round trip p99 ≤ 20 ms.

``--json`` prints one object on the last line: ``presses``, ``ros_p50_ms``, ``ros_p99_ms``,
``inprocess_p50_ms``, ``inprocess_p99_ms``, ``target_p99_ms``, ``met``.

    python bench/ros_roundtrip.py [--quick] [--json] [--presses N]
"""

from __future__ import annotations

import argparse
import json
import os
import random
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

TARGET_P99_MS = 20.0
CLI = [sys.executable, "-m", "shared_autonomy"]
STUDY = """[study]
name = "ros-roundtrip"
layout = "paper"
experiments = ["EXP-5"]
participants = 1
episodes = 200
"""
ENDED = ("learning", "questionnaire", "report", "done", "error", "closed")


def buttons_for(prompt: dict[str, Any], rng: random.Random) -> list[str]:
    """The participant's answer: Good or (one in four) Override at a proposal (one press: it
    rates −1 itself), Continue at a direct window."""
    if prompt["moment"] != "proposal":
        return ["Continue"]
    if prompt["allowed"]["override"] and rng.random() < 0.25:
        return ["Override"]
    return ["Good"]


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


class Watch:
    """The latest state of a console and a condition to wait on."""

    def __init__(self) -> None:
        self.state: dict[str, Any] | None = None
        self.at = 0.0
        self.changed = threading.Condition()

    def put(self, state: dict[str, Any]) -> None:
        now = time.perf_counter()
        with self.changed:
            self.state, self.at = state, now
            self.changed.notify_all()

    def next_prompt(self, old: int | None, timeout: float = 60.0) -> tuple[dict[str, Any], float]:
        def ready() -> bool:
            s = self.state
            return s is not None and (
                (s["prompt"] is not None and s["prompt"]["id"] != old) or s["phase"] in ENDED
            )

        with self.changed:
            if not self.changed.wait_for(ready, timeout):
                raise TimeoutError(f"no new prompt within {timeout} s: {self.state}")
            assert self.state is not None
            return self.state, self.at


def drive(watch: Watch, press: Callable[[str], None], presses: int) -> list[float]:
    """Answer prompts until ``presses`` round trips are timed; return them, s."""
    rng = random.Random(0)
    times: list[float] = []
    old: int | None = None
    while len(times) < presses:
        state, _ = watch.next_prompt(old)
        if state["prompt"] is None:  # an update between episodes: wait for the next prompt
            time.sleep(0.001)
            continue
        old = state["prompt"]["id"]
        names = buttons_for(state["prompt"], rng)
        for name in names[:-1]:
            press(name)
        sent = time.perf_counter()
        press(names[-1])
        after, arrived = watch.next_prompt(old)
        if after["prompt"] is not None:
            times.append(arrived - sent)
    return times


def over_ros(presses: int, folder: Path) -> list[float]:
    port = free_port()
    uri = f"http://127.0.0.1:{port}/"
    env = {**os.environ, "ROS_MASTER_URI": uri, "ROS_IP": "127.0.0.1"}
    os.environ.update(ROS_MASTER_URI=uri, ROS_IP="127.0.0.1")
    study = folder / "study.toml"
    study.write_text(STUDY, encoding="utf-8")
    log = (folder / "ros.log").open("w")
    started = [subprocess.Popen(["rosmaster", "--core", "-p", str(port)], env=env, stdout=log,
                                stderr=subprocess.STDOUT)]  # fmt: skip
    try:
        from shared_autonomy.ros.node import init_node, load_rospy, wait_for_master

        wait_for_master(20.0)
        arm = ["ros-arm", "--backend", "grid", "--study", str(study)]
        serve = ["serve", "--transport", "ros", "--study", str(study), "--port", "0",
                 "--db", str(folder / "ros.sqlite"), "--participant", "bench"]  # fmt: skip
        for args in (arm, serve):
            started.append(subprocess.Popen([*CLI, *args], env=env, stdout=log, stderr=log))
        rospy = load_rospy()
        init_node("ros_roundtrip_bench")
        from sensor_msgs.msg import Joy
        from std_msgs.msg import String

        watch = Watch()
        rospy.Subscriber(
            "/shared_autonomy/proposal", String, lambda m: watch.put(json.loads(m.data)),
            tcp_nodelay=True,
        )  # fmt: skip
        joy = rospy.Publisher("/joy", Joy, queue_size=100, tcp_nodelay=True)
        index = {"Good": 0, "Bad": 1, "Override": 2, "Continue": 3}
        rest = Joy(buttons=[0] * 15, axes=[0.0] * 8)

        def press(name: str) -> None:
            buttons = [0] * 15
            buttons[index[name]] = 1
            joy.publish(Joy(buttons=buttons, axes=[0.0] * 8))
            joy.publish(rest)

        deadline = time.monotonic() + 120
        while joy.get_num_connections() == 0 or watch.state is None:
            if time.monotonic() > deadline:
                raise TimeoutError(f"serve did not join the graph; see {folder / 'ros.log'}")
            time.sleep(0.05)
        drive(watch, press, 20)  # warm-up: connections, caches
        return drive(watch, press, presses)
    finally:
        for process in reversed(started):
            process.terminate()
            try:
                process.wait(15)
            except subprocess.TimeoutExpired:
                process.kill()
        log.close()


def in_process(presses: int, folder: Path) -> list[float]:
    import tomllib

    from shared_autonomy.console import build_console
    from shared_autonomy.study.config import StudyConfig

    data = tomllib.loads(STUDY)["study"]
    data["experiments"] = tuple(data["experiments"])
    console = build_console(StudyConfig(**data), folder / "local.sqlite", "bench", port=0)
    watch = Watch()
    console.operator.subscribe(watch.put)
    console.start()
    try:

        def press(name: str) -> None:
            reason = console.operator.press(name)
            assert reason is None, reason

        drive(watch, press, 20)
        return drive(watch, press, presses)
    finally:
        console.stop()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="200 round trips instead of 1,000")
    parser.add_argument("--presses", type=int, help="round trips to time")
    parser.add_argument("--json", action="store_true", help="one JSON object on the last line")
    args = parser.parse_args()
    from shared_autonomy.ros.node import available

    reason = available()
    if reason is not None:
        print(f"ROS 1 is not installed here: {reason}")
        if args.json:
            print(json.dumps({"skipped": reason}))
        return
    n = args.presses or (200 if args.quick else 1000)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        local = np.array(in_process(n, folder)) * 1e3
        ros = np.array(over_ros(n, folder)) * 1e3
    l50, l99 = (float(np.percentile(local, q)) for q in (50, 99))
    r50, r99 = (float(np.percentile(ros, q)) for q in (50, 99))
    print(f"decision round trip, press → next prompt ({n:,} each; paper layout, EXP-5)")
    print(f"{'path':<44}{'p50 ms':>9}{'p99 ms':>9}{'× in-process p99':>18}")
    print(f"{'in-process: WebOperator.press → snapshot':<44}{l50:>9.2f}{l99:>9.2f}{1.0:>18.2f}")
    print(f"{'ROS: /joy → /shared_autonomy/proposal':<44}{r50:>9.2f}{r99:>9.2f}{r99 / l99:>18.2f}")
    met = r99 <= TARGET_P99_MS
    print(f"target: ROS p99 ≤ {TARGET_P99_MS:g} ms: {'met' if met else 'NOT met'}")
    if args.json:
        figures = {
            "presses": n,
            "ros_p50_ms": round(r50, 3),
            "ros_p99_ms": round(r99, 3),
            "inprocess_p50_ms": round(l50, 3),
            "inprocess_p99_ms": round(l99, 3),
            "target_p99_ms": TARGET_P99_MS,
            "met": met,
        }
        print(json.dumps(figures))


if __name__ == "__main__":
    main()
