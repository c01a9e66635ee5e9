"""``shared-autonomy ros-arm``: the grid or the simulated Jaco arm behind the ROS topics."""

from __future__ import annotations

import argparse
import contextlib
import sys
import time
from typing import Any


def add_parser(commands: Any) -> None:
    parser = commands.add_parser(
        "ros-arm",
        help="run a stand-in arm behind the ROS topics (no hardware needed)",
        description=(
            "Run a stand-in arm node: every command on /shared_autonomy/command (the "
            "study's `serve --transport ros`) is executed on the instant grid or the "
            "simulated Kinova Jaco in MuJoCo (extra `robot`), and its arrival reported on "
            "/shared_autonomy/arrived; the MuJoCo arm publishes its joints on /joint_states. "
            "The master from ROS_MASTER_URI. Stop with Ctrl-C."
        ),
    )
    parser.add_argument(
        "--backend", choices=("grid", "mujoco"), default="grid", help="the arm (default grid)"
    )
    parser.add_argument(
        "--layout", help="shipped layout name, or a TOML or YAML file (default: the study's)"
    )
    parser.add_argument("--study", metavar="FILE", help="study file: its layout and [ros] section")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from shared_autonomy.ros.arm import make_arm
    from shared_autonomy.ros.node import (
        MasterUnavailable,
        check_registered_master,
        load_rospy,
        master_uri,
    )
    from shared_autonomy.study.config import StudyConfig, load_study_config

    config = load_study_config(args.study) if args.study else StudyConfig()
    layout = args.layout or config.layout
    arm = make_arm(args.backend, layout, config.ros)
    c = config.ros
    print(
        f"ros-arm: {args.backend} arm, layout {layout!r}, master {master_uri()}: commands on "
        f"{c.topic('command')}, arrivals on {c.topic('arrived')}",
        flush=True,
    )
    rospy = load_rospy()
    lost: str | None = None
    with contextlib.suppress(KeyboardInterrupt):
        while not rospy.is_shutdown():
            time.sleep(c.master_check_s)
            try:
                check_registered_master(max(c.master_check_s, 1.0))
            except MasterUnavailable as error:
                lost = str(error)
                break
    arm.close()
    rospy.signal_shutdown("ros-arm stopped")
    print(f"ros-arm: stopped after {arm.executed} commands", flush=True)
    if lost is not None:
        print(f"shared-autonomy ros-arm: {lost}", file=sys.stderr)
        return 1
    return 0
