"""The ROS transport's plain parts, no ROS needed: the [ros] settings, Joy decoding, the
messages' content and the target poses."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from shared_autonomy.env import load_layout
from shared_autonomy.errors import ConfigError
from shared_autonomy.robot.poses import CellPoses
from shared_autonomy.ros import JoyDecoder, RosConfig
from shared_autonomy.ros.messages import (
    Command,
    command_text,
    parse_command,
    quaternion,
    target_pose,
)
from shared_autonomy.study.config import StudyConfig, load_study_config


def test_the_study_file_sets_the_mapping_and_the_default_is_the_consoles_gamepad(
    tmp_path: Path,
) -> None:
    assert StudyConfig().ros == RosConfig()
    default = RosConfig()
    assert (default.button_good, default.button_bad) == (0, 1)
    assert (default.button_override, default.button_continue) == (2, 3)
    assert default.dpad_axes == (6, 7) and default.dpad_buttons == (11, 12, 13, 14)
    path = tmp_path / "study.toml"
    path.write_text(
        "[ros]\nbutton_good = 4\ndpad_axes = [0, 1]\narrival_timeout_s = 2.5\n"
        'namespace = "/lab/sa"\n',
        encoding="utf-8",
    )
    ros = load_study_config(path).ros
    assert ros.button_good == 4 and ros.dpad_axes == (0, 1) and ros.arrival_timeout_s == 2.5
    assert ros.topic("arrived") == "/lab/sa/arrived"
    assert "ros" not in StudyConfig(ros=ros).settings()  # transport, not a result setting


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("button_bad = 0", "[ros] buttons button_good and button_bad are both 0"),
        ("button_good = 13", "[ros] buttons button_good and dpad_buttons[2] are both 13"),
        ("button_good = -1", "[ros] field 'button_good' = -1 must be an index 0..127"),
        ('button_good = "A"', "[ros] field 'button_good' = 'A' must be an index 0..127"),
        ("button_good = true", "[ros] field 'button_good' = True must be an index 0..127"),
        ("dpad_axes = [6]", "[ros] field 'dpad_axes' = (6,) must be a list of 2 indices"),
        ("dpad_axes = [6, 6]", "[ros] field 'dpad_axes' = [6, 6] repeats an axis"),
        ("arrival_timeout_s = 0", "'arrival_timeout_s' = 0 must be a number above 0"),
        ("arrival_timeout_s = inf", "'arrival_timeout_s' = inf must be a number above 0"),
        (
            "master_check_s = 1e10",  # past threading.TIMEOUT_MAX a wait raised OverflowError
            "'master_check_s' = 10000000000.0 must be a number above 0 and at most 31536000 s",
        ),
        ("axis_threshold = 1.5", "'axis_threshold' = 1.5 must be a number above 0 and at most 1"),
        ('joy_topic = "my joy"', "[ros] field 'joy_topic' = 'my joy' is not a ROS name"),
        ("speed = 2", "unknown field 'ros.speed'; allowed: arrival_timeout_s, axis_threshold"),
    ],
)
def test_a_bad_ros_setting_names_the_field(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "study.toml"
    path.write_text(f"[ros]\n{text}\n", encoding="utf-8")
    with pytest.raises(ConfigError) as raised:
        load_study_config(path)
    assert message in str(raised.value)


def test_a_press_is_a_button_going_down_and_a_held_one_counts_once() -> None:
    decoder = JoyDecoder(RosConfig())
    rest_buttons, rest_axes = [0] * 15, [0.0] * 8
    assert decoder.presses(rest_buttons, rest_axes) == []
    a = [1] + [0] * 14
    assert decoder.presses(a, rest_axes) == ["Good"]
    assert decoder.presses(a, rest_axes) == []  # held
    assert decoder.presses(rest_buttons, rest_axes) == []  # released
    assert decoder.presses(a, rest_axes) == ["Good"]  # pressed again
    # The D-pad as axes: +1 left / forward, −1 right / back, past the threshold only.
    for value, index, name in ((1.0, 6, "Left"), (-1.0, 6, "Right"), (1.0, 7, "Forward"),
                               (-1.0, 7, "Back")):  # fmt: skip
        axes = list(rest_axes)
        axes[index] = 0.4
        assert decoder.presses(rest_buttons, axes) == []
        axes[index] = value
        assert decoder.presses(rest_buttons, axes) == [name]
        assert decoder.presses(rest_buttons, rest_axes) == []
    # The D-pad as buttons 11..14 = Left, Right, Forward, Back.
    for index, name in zip((11, 12, 13, 14), ("Left", "Right", "Forward", "Back"), strict=True):
        buttons = list(rest_buttons)
        buttons[index] = 1
        assert decoder.presses(buttons, rest_axes) == [name]
        assert decoder.presses(rest_buttons, rest_axes) == []
    # B and X in one reading: one Override (it rates −1 itself), not a Bad that lets it run.
    assert decoder.presses([0, 1, 1, 0], []) == ["Override"]


def test_a_short_reading_and_another_mapping() -> None:
    decoder = JoyDecoder(RosConfig(button_good=7, dpad_axes=(0, 1), dpad_buttons=(20, 21, 22, 23)))
    assert decoder.presses([1, 0], []) == []  # button 7 is not in a 2-button reading
    assert decoder.presses([0] * 8, [0.0, -0.9]) == ["Back"]
    assert decoder.presses([0] * 7 + [1], [0.0, -0.9]) == ["Good"]
    decoder.reset()
    assert decoder.presses([0] * 7 + [1], [0.0, -0.9]) == ["Good", "Back"]


def test_commands_round_trip_and_a_malformed_one_says_what_is_wrong() -> None:
    command = Command(seq=3, op="undo", cell=(0, 1), start=(1, 1), carrying=True)
    text = command_text(3, "undo", (0, 1), start=(1, 1), carrying=True)
    assert json.loads(text) == {"seq": 3, "op": "undo", "cell": [0, 1], "start": [1, 1],
                                "carrying": True}  # fmt: skip
    assert parse_command(text) == command
    for bad, message in (
        ("not json", "is not JSON"),
        ('{"op": "dance", "seq": 1, "cell": [0, 0]}', "field 'op' must be one of"),
        ('{"op": "move", "seq": "1", "cell": [0, 0]}', "field 'seq' = '1' must be an integer"),
        ('{"op": "move", "seq": 1, "cell": [0]}', "field 'cell' = [0] must be a cell"),
    ):
        with pytest.raises(ConfigError, match=message.replace("[", r"\[")):
            parse_command(bad)
    with pytest.raises(ConfigError, match="operation 'fly'"):
        command_text(1, "fly", (0, 0))


def test_the_quaternion_is_scipys_and_the_pose_is_the_cells() -> None:
    rng = np.random.default_rng(4)
    for matrix in Rotation.random(200, random_state=rng).as_matrix():
        ours = np.array(quaternion(matrix))
        theirs = Rotation.from_matrix(matrix).as_quat()  # (x, y, z, w)
        assert min(np.abs(ours - theirs).max(), np.abs(ours + theirs).max()) < 1e-9
        assert ours[3] >= 0
    poses = CellPoses(load_layout("paper"))
    workspace = poses.workspace
    for op, carrying, height in (
        ("move", False, workspace.travel_height),
        ("move", True, workspace.carry_height),
        ("grab", False, workspace.grasp_height),
        ("release", True, workspace.grasp_height),
    ):
        position, orientation = target_pose(poses, op, (2, 1), carrying)
        np.testing.assert_allclose(position, poses.position((2, 1), height))
        rotation = Rotation.from_quat(orientation).as_matrix()
        np.testing.assert_allclose(rotation, poses.approach((2, 1)), atol=1e-12)


def test_serve_over_ros_without_ros_or_its_master_exits_2_saying_what_to_do(
    tmp_path: Path,
) -> None:
    import os
    import socket
    import subprocess
    import sys

    command = [sys.executable, "-m", "shared_autonomy", "serve", "--transport", "ros",
               "--db", str(tmp_path / "study.sqlite"), "--port", "0"]  # fmt: skip
    absent = {**os.environ, "SHARED_AUTONOMY_ROS_PATH": str(tmp_path / "no-ros")}
    probe = "import importlib.util; print(importlib.util.find_spec('rospy') is None)"
    own = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True)
    if own.stdout.strip() == "True":  # not importable from the environment itself
        done = subprocess.run(command, env=absent, capture_output=True, text=True, timeout=120)
        assert done.returncode == 2, done.stderr
        assert "ROS 1 is not installed: on Debian, `apt-get install ros-core" in done.stderr
    from shared_autonomy.ros.node import available

    if available() is None:
        with socket.socket() as sock:
            sock.bind(("127.0.0.1", 0))
            port = sock.getsockname()[1]
        nobody = {**os.environ, "ROS_MASTER_URI": f"http://127.0.0.1:{port}/"}
        done = subprocess.run(command, env=nobody, capture_output=True, text=True, timeout=120)
        assert done.returncode == 2
        assert f"the ROS master at http://127.0.0.1:{port}/ does not answer" in done.stderr
        assert "start it (`roscore`, or `rosmaster --core`)" in done.stderr
    assert not (tmp_path / "study.sqlite").exists()  # nothing was created


def test_the_display_topic_carries_the_participants_blinded_view() -> None:
    """What ``/shared_autonomy/proposal`` carries never names the condition, and the bars
    only where the study shows them to the participant."""
    import contextlib
    import threading
    import time

    from shared_autonomy.channels import Allowed, Moment, Prompt, WorldView
    from shared_autonomy.console import ConsoleClosed, WebOperator
    from shared_autonomy.operators.base import EpisodeStart
    from shared_autonomy.ros.messages import proposal_text
    from shared_autonomy.study.procedure import ProcedureConfig

    world = WorldView((0, 0), 0, 1, ((2, 2),), (0, 3), ((2, 2),), (True, True, True, False))
    shown = Prompt(
        Moment.PROPOSAL, Allowed(rating=True, override=True), world, "EXP-5", 3, 0,
        proposal=1, probs=(0.1, 0.7, 0.1, 0.1), prior=(0.4, 0.3, 0.2, 0.1), proposed_by="shft",
    )  # fmt: skip
    for bars in (False, True):
        op = WebOperator(load_layout("lab"), poll_s=0.01, procedure=ProcedureConfig(bars=bars))
        op.begin_episode(EpisodeStart("EXP-5", 3, 0, ((2, 2),), (0, 3)))

        def respond(op: WebOperator = op) -> None:
            with contextlib.suppress(ConsoleClosed):  # closed below, while it waits
                op.respond(shown)

        waiting = threading.Thread(target=respond, daemon=True)
        waiting.start()
        deadline = time.monotonic() + 60
        while op.snapshot()["prompt"] is None:
            assert time.monotonic() < deadline, "no prompt was shown in 60 s"
            time.sleep(0.002)
        text = proposal_text(op.snapshot())
        data = json.loads(text)
        assert "EXP" not in text and "SHFT" not in text and "shft" not in data["message"]
        assert "lh_step" not in data and "experiment" not in data
        assert "proposed_by" not in data["prompt"]
        assert data["episode"] == 4 and data["proposal"] == {"action": 1, "name": "Right"}
        assert (data["prior"] is not None) is bars and (data["posterior"] is not None) is bars
        op.close()


def test_an_arm_of_another_layout_refuses_the_episodes_home_before_any_move() -> None:
    """A stand-in arm started for `paper` beside a `lab` study refused the first grab, with
    the episode's steps already committed; the home command now names the study's layout."""
    from shared_autonomy.robot import GridBackend
    from shared_autonomy.ros.arm import execute
    from shared_autonomy.ros.messages import layout_identity

    lab = layout_identity(load_layout("lab"))
    text = command_text(1, "home", (0, 0), layout=lab)
    assert json.loads(text)["layout"] == {"name": "lab", "sha256": lab[1]}
    command = parse_command(text)
    assert command.layout == lab
    with pytest.raises(ConfigError, match=r"the study plays layout 'lab', this arm 'paper'"):
        execute(GridBackend(load_layout("paper")), command)
    execute(GridBackend(load_layout("lab")), command)  # the same layout goes home
    execute(GridBackend(load_layout("paper")), parse_command(command_text(1, "home", (0, 0))))
    with pytest.raises(ConfigError, match="field 'layout'"):
        parse_command('{"op": "home", "seq": 1, "cell": [0, 0], "layout": "lab"}')
