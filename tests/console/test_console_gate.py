"""The gate between episodes (``[procedure] gate = "participant"``): the next episode begins
only when Continue is pressed — on the page, by key, or on the controller (ROS)."""

from __future__ import annotations

import threading
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest
from console_kit import (
    Interrupted,
    StopsAfter,
    api_state,
    choose_press,
    lab_study,
    open_console,
    page_state,
    press,
)

from shared_autonomy.console import ConsoleClosed, WebOperator
from shared_autonomy.env import load_layout
from shared_autonomy.errors import ConfigError
from shared_autonomy.operators import ScriptedOperator
from shared_autonomy.store import read_study_frames
from shared_autonomy.study.procedure import ProcedureConfig
from shared_autonomy.study.runner import execute_run, prepare_human

GATED = ProcedureConfig(gate="participant")


def test_the_gate_waits_for_continue_and_nothing_else() -> None:
    op = WebOperator(load_layout("lab"), poll_s=0.01)
    passed: list[bool] = []
    thread = threading.Thread(target=lambda: passed.append(op.wait_at_gate(1, 3) is None))
    thread.start()
    deadline = time.monotonic() + 10
    while op.snapshot()["phase"] != "gate":
        assert time.monotonic() < deadline
        time.sleep(0.002)
    state = op.snapshot()
    assert state["message"] == (
        "Episode 1 of 3 is done. Press Continue when the scene is reset and you are ready for "
        "the next one."
    )
    assert [n for n, b in state["buttons"].items() if b["enabled"]] == ["Continue"]
    assert op.press("Good").startswith("no prompt is open (Episode 1 of 3 is done.")
    time.sleep(0.05)
    assert thread.is_alive() and not passed
    assert op.press("Continue") is None  # the page's button, a key, or the controller's Y
    thread.join(10)
    assert passed == [True] and op.snapshot()["phase"] == "running"
    assert op.proceed() == "nothing waits for Continue now (the next episode begins)"


def test_closing_the_console_at_the_gate_stops_the_runner_cleanly() -> None:
    op = WebOperator(load_layout("lab"), poll_s=0.01)
    raised: list[BaseException] = []

    def wait() -> None:
        try:
            op.wait_at_gate(2, 3)
        except ConsoleClosed as error:
            raised.append(error)

    thread = threading.Thread(target=wait)
    thread.start()
    while op.snapshot()["phase"] != "gate":
        time.sleep(0.002)
    op.close()
    thread.join(10)
    assert len(raised) == 1 and "gate" in str(raised[0])


def test_a_bad_gate_names_the_field() -> None:
    with pytest.raises(ConfigError, match=r"\[procedure\] field 'gate' = 'robot' must be one of"):
        ProcedureConfig(gate="robot")


def test_a_gated_console_holds_the_next_episode_until_continue(
    make_console: Any, new_page: Any
) -> None:
    console = make_console("EXP-1", episodes=2, procedure=GATED, report=False)
    page = new_page()
    state = open_console(page, console)
    while state["phase"] == "prompt":
        state = press(page, choose_press(state))
    page.wait_for_function("() => window.saConsole.state.phase === 'gate'")
    instruction = page.locator("#instruction")
    assert instruction.is_visible() and instruction.inner_text().startswith("Episode 1 of 2 is")
    time.sleep(0.3)  # nothing moves on its own
    assert api_state(console)["phase"] == "gate"
    frames = read_study_frames(str(console.specs[0].db))
    assert list(frames["episodes"].lh_step) == [0]  # the first episode is stored already
    continue_button = page.get_by_role("button", name="Continue", exact=True)
    assert continue_button.is_enabled()
    continue_button.click()
    page.wait_for_function("() => window.saConsole.state.prompt !== null")
    assert page_state(page)["episode"] == 2
    state = page_state(page)
    while state["phase"] == "prompt":
        state = press(page, choose_press(state))
    page.wait_for_function("() => window.saConsole.state.phase === 'questionnaire'")  # no gate


def _stop_on_episode(lh_step: int) -> None:
    raise Interrupted  # stopped at the gate after its first episode


@pytest.mark.parametrize(
    ("where", "message"),
    [
        ("mid-episode", "Episode 1 starts again from its first step. Press Continue when the"),
        ("at the gate", "The study continues with episode 2. Press Continue when the scene"),
    ],
)
def test_a_restarted_gated_console_waits_before_its_first_episode(
    make_console: Any, policy_file: str, tmp_path: Path, where: str, message: str
) -> None:
    """The scene is not known to be reset after a restart, and the robot may move before the
    first question: the first episode waits for Continue, as between two episodes."""
    db = tmp_path / "lab" / "study.sqlite"
    config = replace(lab_study(policy_file, ("EXP-1",), 2), procedure=GATED)
    store, _, specs = prepare_human(config, db, "H01")
    store.close()
    with pytest.raises(Interrupted):
        if where == "mid-episode":
            execute_run(specs[0], operator=StopsAfter(3))
        else:
            execute_run(specs[0], operator=ScriptedOperator(), on_episode=_stop_on_episode)
    console = make_console("EXP-1", episodes=2, db=db, procedure=GATED, report=False)
    deadline = time.monotonic() + 60
    while (state := api_state(console))["phase"] != "gate":
        assert state["phase"] in {"starting", "running"} and time.monotonic() < deadline
        time.sleep(0.02)
    assert state["message"].startswith(message) and state["prompt"] is None
    time.sleep(0.3)  # nothing moves on its own
    assert api_state(console)["phase"] == "gate"
    assert console.operator.proceed() is None
    while (state := api_state(console))["prompt"] is None:
        assert time.monotonic() < deadline
        time.sleep(0.02)
    assert state["lh_step"] == (0 if where == "mid-episode" else 1)
