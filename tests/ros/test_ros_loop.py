"""The study over real ROS 1: a master on 127.0.0.1, the stand-in arm node, a scripted
participant publishing ``sensor_msgs/Joy``, the database checked against the same person's
run through the in-process session."""

from __future__ import annotations

import itertools
import json
import signal
import sqlite3
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from ros_kit import (
    ANSWERS,
    REASON,
    JoyParticipant,
    Master,
    PressOperator,
    Process,
    answer_questionnaire,
    api_state,
    start_arm,
    write_study,
)

from shared_autonomy.ros import RosConfig
from shared_autonomy.store import read_study_frames
from shared_autonomy.study.config import load_study_config
from shared_autonomy.study.runner import execute_run, prepare_human

pytestmark = pytest.mark.skipif(REASON is not None, reason=str(REASON))

PERSON = "P-ros"
VOLATILE = {"id", "run_id", "episode_id", "participant_id", "study_id", "started_at",
            "finished_at", "duration_s", "created_at", "shown_wall", "shown_s", "decision_s",
            "plan_decision_s"}  # fmt: skip


def comparable(db: Path) -> dict[str, pd.DataFrame]:
    """The tables that say what happened, without ids, clocks and durations."""
    frames = read_study_frames(str(db))
    out = {}
    for name in ("episodes", "steps", "updates", "checkpoints", "questionnaire"):
        frame = frames[name]
        keep = [c for c in frame.columns if c not in VOLATILE and not c.endswith("_at")]
        if name == "updates":
            frame = frame.assign(stats=frame["stats"].map(_without_durations))
        out[name] = frame[keep].reset_index(drop=True)
    return out


def _without_durations(stats: Any) -> Any:
    if isinstance(stats, dict):
        return {k: v for k, v in stats.items() if "duration" not in k and not k.endswith("_s")}
    return stats


def in_process(study: Path, db: Path) -> None:
    config = load_study_config(study)
    store, _, specs = prepare_human(config, db, PERSON)
    store.close()
    for spec in specs:
        execute_run(spec, operator=PressOperator(), questionnaire=lambda _: ANSWERS)


def drive(person: JoyParticipant, console: Any, runs: int) -> int:
    """Answer every prompt with the scripted presses and each questionnaire with ANSWERS, until
    ``runs`` questionnaires are answered; return the prompts answered."""
    answered, old, questionnaires = 0, None, 0
    while questionnaires < runs:
        state = person.next_prompt(old)
        if state["phase"] == "questionnaire" and state["prompt"] is None:
            run = console.operator.snapshot()["questionnaire"]["run"]
            assert console.operator.submit_questionnaire(run, list(ANSWERS.values())) is None
            questionnaires += 1
            person.wait(lambda s: s["phase"] != "questionnaire")
            continue
        assert state["phase"] == "prompt", state
        old = state["prompt"]["id"]
        person.answer(state)
        answered += 1
    return answered


@contextmanager
def ros_study(master: Master, study: Path, db: Path) -> Iterator[tuple[Any, JoyParticipant]]:
    """The stand-in arm, the ROS console in this process and the scripted person at /joy."""
    from shared_autonomy.ros.transport import build_ros_console

    arm = start_arm(master.env, study)
    person = JoyParticipant()
    console = build_ros_console(load_study_config(study), db, PERSON, port=0)
    try:
        console.start()
        person.connected()
        yield console, person
    finally:
        console.stop()
        person.close()
        arm.stop()


def test_the_ros_path_stores_what_the_in_process_session_stores(
    ros_master: Master, policy_file: str, tmp_path: Path
) -> None:
    study = write_study(tmp_path / "study.toml", policy_file, ("EXP-2", "EXP-5"))
    with ros_study(ros_master, study, tmp_path / "ros.sqlite") as (console, person):
        answered = drive(person, console.console, runs=2)
        person.wait(lambda s: s["phase"] == "done", timeout=60)
    assert console.stopped is None and answered > 10
    in_process(study, tmp_path / "local.sqlite")
    ros, local = comparable(tmp_path / "ros.sqlite"), comparable(tmp_path / "local.sqlite")
    for name in ros:
        pd.testing.assert_frame_equal(ros[name], local[name], check_dtype=False, obj=name)
    assert read_study_frames(str(tmp_path / "ros.sqlite"))["steps"]["decision_s"].notna().all()
    steps = ros["steps"]
    assert steps.override.any() and (steps.rating == 1).any() and (steps.rating == -1).any()
    assert steps.direct_action.notna().any()  # EXP-5's plan-start and after-override windows
    assert list(ros["episodes"].status) == ["complete", "complete"]


def test_a_press_outside_its_window_is_refused_on_the_feedback_topic(
    ros_master: Master, policy_file: str, tmp_path: Path
) -> None:
    study = write_study(tmp_path / "study.toml", policy_file, ("EXP-2",))
    with ros_study(ros_master, study, tmp_path / "ros.sqlite") as (console, person):
        state = person.next_prompt(None)
        prompt = state["prompt"]["id"]
        person.press("Left")  # EXP-2 has no direct actions
        person.wait(lambda _: len(person.feedback) >= 1)
        assert person.feedback[0] == (
            "Left refused: Left is off now: no direct actions in this part: rate the robot's "
            "action, or override it"
        )
        assert console.controller.refusals == [person.feedback[0].split(" refused: ")[1]]
        person.press("Bad")  # one press: a −1 rating, the action runs
        person.next_prompt(prompt)
        counters = console.console.operator.snapshot()["counters"]
        assert counters["n_negative"] == 1 and counters["n_overrides"] == 0


def test_a_lost_arm_stops_the_episode_and_serving_again_resumes_it(
    ros_master: Master, policy_file: str, tmp_path: Path
) -> None:
    study = write_study(
        tmp_path / "study.toml", policy_file, ("EXP-2",), arrival_timeout_s=1.0,
        connect_timeout_s=10.0, master_check_s=0.2,
    )  # fmt: skip
    db = tmp_path / "ros.sqlite"
    serve_args = ["serve", "--transport", "ros", "--study", str(study), "--db", str(db),
                  "--participant", PERSON, "--port", "0"]  # fmt: skip
    arm = start_arm(ros_master.env, study)
    serve = Process(serve_args, ros_master.env)
    person = JoyParticipant()
    try:
        serve.wait_for("open: ")
        person.connected()
        old = None
        for _ in range(3):
            state = person.next_prompt(old)
            old = state["prompt"]["id"]
            person.answer(state)
        state = person.next_prompt(old)  # the fourth proposal is on the arm already
        arm.process.kill()
        arm.wait()
        person.answer(state)
        assert serve.wait(60) == 1
        stopped = [line for line in serve.lines if "the study stopped" in line]
        assert stopped and "RobotLost: the arm did not report arrival on " in stopped[0]
        assert "within 1 s" in stopped[0] and "serve again" in stopped[0]
        # What the arm carried out is committed; nothing it did not report is.
        with sqlite3.connect(db) as connection:  # the half-written episode's rows too
            kept = pd.read_sql_query("SELECT * FROM step ORDER BY id", connection)
        reference_db = tmp_path / "local.sqlite"
        in_process(study, reference_db)
        reference = comparable(reference_db)["steps"]
        n = len(kept)
        assert n >= 3
        columns = [c for c in reference.columns if c in kept.columns]
        pd.testing.assert_frame_equal(
            kept[columns].reset_index(drop=True), reference[columns].head(n), check_dtype=False
        )
        # Serving again replays the half-written episode from its first step.
        person.forget()  # the stopped console's last state
        arm = start_arm(ros_master.env, study)
        serve = Process(serve_args, ros_master.env)
        url = serve.wait_for("open: ").removeprefix("open: ")
        old = None
        while True:
            state = person.next_prompt(old)
            if state["phase"] != "prompt":
                break
            if old is None:
                assert "was interrupted when the console stopped" in api_state(url)["notice"]
            old = state["prompt"]["id"]
            person.answer(state)
        assert state["phase"] == "questionnaire"
        answer_questionnaire(url, list(ANSWERS.values()))
        person.wait(lambda s: s["phase"] == "done", timeout=60)
        serve.process.send_signal(signal.SIGINT)
        assert serve.wait(30) == 0
    finally:
        serve.stop()
        person.close()
        arm.stop()
    ros = comparable(db)
    local = comparable(reference_db)
    for name in ros:
        pd.testing.assert_frame_equal(ros[name], local[name], check_dtype=False, obj=name)


@pytest.mark.parametrize("restarted", [False, True], ids=["lost", "restarted"])
def test_a_lost_or_restarted_master_stops_the_study_with_a_clear_message(
    policy_file: str, tmp_path: Path, restarted: bool
) -> None:
    """A master back within one check answered as if nothing happened, but rospy does not
    register its nodes with the new one: a controller or arm joining after never reaches the
    study. Its new process id gives it away."""
    master = Master(tmp_path / "master.log")  # its own: this one is stopped
    study = write_study(
        tmp_path / "study.toml", policy_file, ("EXP-2",), master_check_s=1.0 if restarted else 0.2
    )
    arm = start_arm(master.env, study)
    serve = Process(
        ["serve", "--transport", "ros", "--study", str(study), "--db", str(tmp_path / "db.sqlite"),
         "--port", "0"],
        master.env,
    )  # fmt: skip
    again = None
    try:
        url = serve.wait_for("open: ").removeprefix("open: ")
        deadline = time.monotonic() + 60
        while api_state(url)["phase"] != "prompt":
            assert time.monotonic() < deadline
            time.sleep(0.05)
        master.stop()
        if restarted:
            again = Master(tmp_path / "master2.log", port=master.port)  # back at once
        # A restart leaves the port closed for a moment: a check in that moment finds no
        # master, one after it another pid (test_a_restarted_master_is_told_by_its_pid pins
        # that comparison); either way the study stops and says why.
        why = ("was restarted (pid", "does not answer") if restarted else ("does not answer",)
        assert serve.wait(30) == 1
        text = "\n".join(serve.lines)
        assert any(f"the ROS master at {master.uri} {w}" in text for w in why), text
        assert "Committed steps are kept; serve again" in text
        assert arm.wait(30) == 1  # the stand-in arm stops too, saying why
        assert any(f"ros-arm: the ROS master at {master.uri} {w}" in arm.lines[-1] for w in why)
    finally:
        serve.stop()
        arm.stop()
        master.stop()
        if again is not None:
            again.stop()


def test_a_restarted_master_is_told_by_its_pid(tmp_path: Path) -> None:
    """rospy does not register its nodes again with a restarted master: the check compares
    the pid of the master that answers with the one the node registered with."""
    from shared_autonomy.ros.node import MasterUnavailable, check_master

    master = Master(tmp_path / "master.log")
    try:
        pid = check_master(5.0, master.uri)
        assert check_master(5.0, master.uri, expected_pid=pid) == pid
        master.stop()
        with pytest.raises(MasterUnavailable, match=r"does not answer"):
            check_master(1.0, master.uri, expected_pid=pid)
        master = Master(tmp_path / "master2.log", port=master.port)
        with pytest.raises(MasterUnavailable, match=rf"was restarted \(pid {pid}, now \d+\)"):
            check_master(5.0, master.uri, expected_pid=pid)
    finally:
        master.stop()


def test_the_mujoco_arm_executes_the_commands_and_publishes_its_joints(
    ros_master: Master, policy_file: str, tmp_path: Path
) -> None:
    pytest.importorskip("mujoco")
    import rospy
    from geometry_msgs.msg import PoseStamped
    from sensor_msgs.msg import JointState

    from shared_autonomy.robot.poses import CellPoses
    from shared_autonomy.ros.backend import RosBackend
    from shared_autonomy.ros.messages import target_pose

    study = write_study(tmp_path / "study.toml", policy_file, ("EXP-2",), arrival_timeout_s=60.0)
    joints: list[Any] = []
    poses: list[Any] = []
    listeners = [
        rospy.Subscriber("/joint_states", JointState, joints.append),
        rospy.Subscriber("/shared_autonomy/target_pose", PoseStamped, poses.append),
    ]
    arm = start_arm(ros_master.env, study, backend="mujoco")
    robot = RosBackend("lab", load_study_config(study).ros)
    try:
        robot.home()
        deadline = time.monotonic() + 30
        while not joints:
            assert time.monotonic() < deadline, "no JointState from the MuJoCo arm"
            time.sleep(0.05)
        first = np.array(joints[-1].position)
        assert list(joints[-1].name) == [f"joint_{i}" for i in range(1, 7)]
        moved = robot.move((0, 0), (1, 0))
        assert moved.reached and moved.cell == (1, 0) and moved.duration_s > 0
        time.sleep(0.5)
        assert not np.allclose(np.array(joints[-1].position), first)  # the arm moved
        published = len(joints)
        back = robot.undo()
        assert back.cell == (0, 0) and robot.cell == (0, 0)
        deadline = time.monotonic() + 30
        while len(joints) == published:  # the arm's last act for a command: its joints
            assert time.monotonic() < deadline, "no JointState after the undo"
            time.sleep(0.05)
        sent = poses[-2]  # the move's target: ring 1, sector 0 at travel height
        expected, _ = target_pose(CellPoses(robot.layout), "move", (1, 0), False)
        got = [sent.pose.position.x, sent.pose.position.y, sent.pose.position.z]
        np.testing.assert_allclose(got, expected, atol=1e-9)
        assert sent.header.frame_id == "base_link"
        arm.process.send_signal(signal.SIGINT)  # Ctrl-C
        # Ctrl-C once the arm is idle (see above). In three fresh clones' suites the MuJoCo arm,
        # interrupted right after its arrival message, never exited; the cause is not known.
        assert arm.wait(90) == 0
        assert arm.lines[-1] == "ros-arm: stopped after 3 commands"  # home, move, undo
    finally:
        robot.close()
        for listener in listeners:
            listener.unregister()
        arm.stop()


def test_without_an_arm_the_first_command_says_which_topics_nobody_serves(
    ros_master: Master,
) -> None:
    from shared_autonomy.errors import RobotLost
    from shared_autonomy.ros.backend import RosBackend

    robot = RosBackend("lab", RosConfig(connect_timeout_s=0.5))
    try:
        with pytest.raises(RobotLost) as raised:
            robot.home()
        assert str(raised.value) == (
            "no arm listens on /shared_autonomy/command and reports on "
            "/shared_autonomy/arrived after 0.5 s: start `shared-autonomy ros-arm` (or the "
            "arm's adapter node) on the same ROS master"
        )
    finally:
        robot.close()


@contextmanager
def watched_arm(master: Master, study: Path) -> Iterator[tuple[Any, list[dict[str, Any]]]]:
    """A study's ``RosBackend`` driving the grid stand-in arm, and every command it sent (as
    JSON, heard on the topic beside the arm), once both listen; all stopped afterwards."""
    import rospy
    from std_msgs.msg import String

    from shared_autonomy.ros.backend import RosBackend

    commands: list[dict[str, Any]] = []
    listener = rospy.Subscriber(
        "/shared_autonomy/command", String, lambda m: commands.append(json.loads(m.data))
    )
    arm = start_arm(master.env, study)
    robot = RosBackend("lab", load_study_config(study).ros)
    try:
        deadline = time.monotonic() + 20
        while robot._command_out.get_num_connections() < 2:  # the arm and the listener
            assert time.monotonic() < deadline
            time.sleep(0.02)
        yield robot, commands
    finally:
        robot.close()
        listener.unregister()
        arm.stop()


def wait_until(condition: Any, seconds: float = 10.0) -> None:
    deadline = time.monotonic() + seconds
    while not condition():
        assert time.monotonic() < deadline
        time.sleep(0.02)


def test_an_undo_tells_the_arm_which_grab_it_takes_back_and_where(
    ros_master: Master, policy_file: str, tmp_path: Path
) -> None:
    from shared_autonomy.robot.poses import CellPoses
    from shared_autonomy.ros.messages import target_pose

    study = write_study(tmp_path / "study.toml", policy_file, ("EXP-2",))
    with watched_arm(ros_master, study) as (robot, commands):
        robot.home()
        for start, end in (((0, 0), (1, 0)), ((1, 0), (2, 0)), ((2, 0), (2, 1)), ((2, 1), (2, 2))):
            robot.move(start, end)
        assert robot.grab((2, 2)).objects == (0,)
        assert robot.undo().cell == (2, 1) and robot.carried == ()
        robot.move((2, 1), (2, 2))
        assert robot.grab((2, 2)).objects == (0,)  # the arm put it back: it stands again
        wait_until(lambda: len(commands) >= 9)
    undo = commands[6]
    poses = CellPoses(robot.layout)
    grasp, _ = target_pose(poses, "release", (2, 2), True)
    travel, _ = target_pose(poses, "undo", (2, 1), False)
    assert undo["op"] == "undo" and undo["cell"] == [2, 1] and undo["start"] == [2, 2]
    assert [r["op"] for r in undo["reverse"]] == ["release"]
    np.testing.assert_allclose(undo["reverse"][0]["pose"]["position"], grasp, atol=1e-6)
    np.testing.assert_allclose(undo["pose"]["position"], travel, atol=1e-6)
    assert undo["pose"]["frame_id"] == "base_link" and not undo["carrying"]
    assert [c["op"] for c in commands] == ["home", *["move"] * 4, "grab", "undo", "move", "grab"]
    first = commands[0]["seq"]  # from a random start: no two serves send one seq
    assert [c["seq"] for c in commands] == list(range(first, first + 9))


def test_an_answer_to_another_command_is_not_taken_for_the_awaited_one(
    ros_master: Master,
) -> None:
    """After a serve that timed out, the arm's late answer to its command satisfied the next
    serve's home, and every call after returned one command early (the arrival was a bare
    Bool). An answer now names its command's seq; another seq is ignored."""
    import rospy
    from std_msgs.msg import String

    from shared_autonomy.ros.backend import RosBackend
    from shared_autonomy.ros.messages import arrival_text, parse_command

    answers = rospy.Publisher("/shared_autonomy/arrived", String, queue_size=10)

    def arm(message: Any) -> None:
        seq = parse_command(message.data).seq
        answers.publish(String(arrival_text(seq + 100, False)))  # a late one, of a failure
        answers.publish(String("not json"))
        time.sleep(0.3)
        answers.publish(String(arrival_text(seq, True)))

    listener = rospy.Subscriber("/shared_autonomy/command", String, arm)
    robot = RosBackend("lab", RosConfig(arrival_timeout_s=10.0))
    try:
        deadline = time.monotonic() + 20
        while robot._arrived_in.get_num_connections() < 1 or answers.get_num_connections() < 1:
            assert time.monotonic() < deadline
            time.sleep(0.02)
        began = time.monotonic()
        robot.home()  # neither the stale failure nor the malformed answer stops it
        moved = robot.move((0, 0), (1, 0))
        assert moved.reached and time.monotonic() - began >= 0.55  # each waited for its own
    finally:
        robot.close()
        listener.unregister()
        answers.unregister()


def test_two_serves_number_their_commands_apart(ros_master: Master) -> None:
    """A serve that timed out on its home (seq 1) was answered late, and the next serve's home,
    seq 1 again, took that answer: seq counted from 1 in every process."""
    from shared_autonomy.ros.backend import RosBackend

    starts = []
    for _ in range(3):
        robot = RosBackend("lab", RosConfig())
        starts.append(robot._seq)
        robot.close()
    assert len(set(starts)) == 3 and all(0 <= s < 2**30 for s in starts)


def test_a_second_object_stored_is_released_at_its_own_spot(
    ros_master: Master, policy_file: str, tmp_path: Path
) -> None:
    """Every release went to the storage cell's key point, so a real arm dropped the second
    object on the first, where the books and the simulated arm put it beside (spot 1)."""
    from shared_autonomy.robot.poses import CellPoses

    study = write_study(tmp_path / "study.toml", policy_file, ("EXP-2",))
    with watched_arm(ros_master, study) as (robot, commands):

        def walk(*cells: tuple[int, int]) -> None:
            for start, end in itertools.pairwise(cells):
                robot.move(start, end)

        robot.home()
        walk((0, 0), (1, 0), (2, 0), (2, 1), (2, 2))
        robot.grab((2, 2))
        walk((2, 2), (1, 2), (0, 2), (0, 3))
        robot.release((0, 3))
        walk((0, 3), *((0, t) for t in range(2, -4, -1)), (1, -3))
        robot.grab((1, -3))
        walk((1, -3), *((0, t) for t in range(-3, 4)))
        robot.release((0, 3))
        wait_until(lambda: sum(c["op"] == "release" for c in commands) >= 2)
    first, second = (c for c in commands if c["op"] == "release")
    poses = CellPoses(robot.layout)
    height = poses.workspace.grasp_height
    np.testing.assert_allclose(first["pose"]["position"], poses.slot((0, 3), 0, height), atol=1e-6)
    np.testing.assert_allclose(second["pose"]["position"], poses.slot((0, 3), 1, height), atol=1e-6)
    assert not np.allclose(first["pose"]["position"], second["pose"]["position"])
