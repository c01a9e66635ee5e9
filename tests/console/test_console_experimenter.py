"""The experimenter's dashboard: pause and resume, replay or end the episode under way, the
gate that only the experimenter opens, and the sockets' roles (no browser; see
``test_console_blinded.py`` for the pages)."""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable
from typing import Any

import pandas as pd
import pytest
from console_kit import choose_press
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from shared_autonomy.console import Console, WebOperator
from shared_autonomy.console.web_operator import PAUSED
from shared_autonomy.store import read_study_frames
from shared_autonomy.study.procedure import ProcedureConfig
from shared_autonomy.study.questionnaire import ITEMS

SCORES = [5] * len(ITEMS)
KEPT = ["lh_step", "seed", "success", "truncated", "episode_length", "n_positive", "n_overrides"]
STEP_KEPT = ["lh_step", "step", "source", "action", "rating", "override", "direct_action"]


def wait_for(op: WebOperator, done: Callable[[dict[str, Any]], bool], timeout: float = 60) -> Any:
    deadline = time.monotonic() + timeout
    while True:
        state = op.snapshot()
        if done(state):
            return state
        assert time.monotonic() < deadline, state
        time.sleep(0.002)


class Participant(threading.Thread):
    """Presses as :func:`console_kit.choose_press` says, answers the questionnaire with 5s,
    and calls ``at_prompt(n, state)`` before answering its n-th prompt (1-based); a
    ``True`` from it means "do not answer this one now" (the experimenter acted)."""

    def __init__(
        self, op: WebOperator, at_prompt: Callable[[int, dict[str, Any]], bool] | None = None
    ) -> None:
        super().__init__(daemon=True)
        self.op, self.at_prompt = op, at_prompt
        self.answered = 0
        self.seen: set[int] = set()

    def run(self) -> None:
        op = self.op
        while True:
            state = op.snapshot()
            phase = state["phase"]
            if phase in ("done", "error", "closed"):
                return
            prompt = state["prompt"]
            if phase == "questionnaire":
                op.submit_questionnaire(state["questionnaire"]["run"], SCORES)
            elif prompt is not None and prompt["id"] not in self.seen and not state["paused"]:
                self.seen.add(prompt["id"])
                if self.at_prompt is not None and self.at_prompt(len(self.seen), state):
                    continue
                if op.press(choose_press(state)) is None:
                    self.answered += 1
            time.sleep(0.001)


def run_through(console: Console, at_prompt: Any = None) -> dict[str, pd.DataFrame]:
    participant = Participant(console.operator, at_prompt)
    participant.start()
    participant.join(120)
    assert not participant.is_alive()
    assert console.operator.snapshot()["phase"] == "done", console.operator.snapshot()["message"]
    return read_study_frames(str(console.specs[0].db))


def stored(frames: dict[str, pd.DataFrame]) -> tuple[list[Any], list[Any]]:
    episodes = frames["episodes"].sort_values("lh_step")[KEPT].to_dict("records")
    steps = frames["steps"].sort_values(["lh_step", "step"])[STEP_KEPT].to_dict("records")
    return episodes, steps


def test_a_replayed_episode_is_played_again_from_its_first_step_and_nothing_of_it_is_kept(
    make_console: Any,
) -> None:
    reference = stored(run_through(make_console("EXP-5", episodes=2, report=False)))
    console = make_console("EXP-5", episodes=2, report=False)
    op = console.operator

    def replay_once(n: int, state: dict[str, Any]) -> bool:
        if n != 3:
            return False
        assert op.replay_episode() is None
        return True

    frames = run_through(console, replay_once)
    assert stored(frames) == reference  # as if the first three answers were never given
    assert frames["episodes"].ended_by.isna().all()


def test_an_interrupt_needs_an_episode_under_way_and_is_asked_once() -> None:
    from shared_autonomy.env import load_layout
    from shared_autonomy.operators import EpisodeInterrupted, EpisodeStart

    layout = load_layout("lab")
    op = WebOperator(layout, poll_s=0.01)
    assert op.replay_episode() == "no episode is under way (the console is starting)"
    op.begin_episode(EpisodeStart("EXP-1", 2, 7, layout.objects, layout.storage))
    assert op.replay_episode() is None
    assert op.end_episode_now() == "the episode is being stopped already (replay)"
    assert op.snapshot()["stopping"] == "replay"
    with pytest.raises(EpisodeInterrupted):  # the episode ended first: the replay happens now
        op.end_episode(False)
    assert op.snapshot()["stopping"] is None and not op.snapshot()["in_episode"]


def test_an_ended_episode_is_kept_up_to_its_last_step_marked_and_learned_from(
    make_console: Any,
) -> None:
    console = make_console("EXP-2", episodes=2, report=False)
    op = console.operator

    def end_at_fourth(n: int, state: dict[str, Any]) -> bool:
        if n == 4:
            assert state["in_episode"] and state["lh_step"] == 0
            assert op.end_episode_now() is None
            return True
        return False

    frames = run_through(console, end_at_fourth)
    episodes = frames["episodes"].sort_values("lh_step")
    first, second = episodes.iloc[0], episodes.iloc[1]
    assert first.ended_by == "experimenter" and bool(first.truncated) and not bool(first.success)
    assert first.episode_length == 3 == (frames["steps"].lh_step == 0).sum()
    assert pd.isna(second.ended_by)  # the study went on with the next episode
    assert set(frames["updates"].episode_id) >= {first.episode_id}  # LHFT learned from it
    assert op.end_episode_now().startswith("no episode is under way")


def test_a_pause_refuses_every_answer_and_is_not_part_of_the_decision_time(
    make_console: Any,
) -> None:
    console = make_console("EXP-1", episodes=1, report=False)
    op = console.operator
    state = wait_for(op, lambda s: s["prompt"] is not None)
    assert op.pause() is None and op.pause() == "the study is paused already"
    paused = op.snapshot()
    assert paused["paused"] and not any(b["enabled"] for b in paused["buttons"].values())
    assert {b["hint"] for b in paused["buttons"].values()} == {PAUSED}
    assert op.press("Good") == PAUSED
    assert op.submit(state["prompt"]["id"], op_signals_good()) == PAUSED
    time.sleep(2.0)  # long beside an answer given right after the resume, on a busy machine too
    assert op.resume() is None and op.resume() == "the study is not paused"
    assert op.paused_s() >= 2.0
    frames = run_through(console)
    assert console.worker.report_dir is None and console.operator.snapshot()["report"] is None
    first = frames["steps"].sort_values("step").iloc[0]
    # Answered right after the resume: with the 2 s pause counted it would be above 2 s.
    assert first.decision_s < 1.5
    assert first.shown_s >= 0


def op_signals_good() -> Any:
    from shared_autonomy.channels import Signals

    return Signals(rating=1)


def test_with_the_experimenters_gate_only_the_dashboard_starts_the_next_episode(
    make_console: Any,
) -> None:
    console = make_console(
        "EXP-1", episodes=2, procedure=ProcedureConfig(gate="experimenter"), report=False
    )
    op = console.operator
    participant = Participant(op)
    participant.start()
    gate = wait_for(op, lambda s: s["phase"] == "gate")
    assert gate["message"].endswith("The experimenter starts the next one when the scene is reset.")
    assert not gate["buttons"]["Continue"]["enabled"]
    assert op.press("Continue") == "the experimenter starts the next episode: please wait"
    assert op.proceed("participant") == "the experimenter starts the next episode: please wait"
    assert op.pause() is None
    assert op.proceed("experimenter") == PAUSED
    assert op.resume() is None
    assert op.proceed("experimenter") is None
    participant.join(120)
    assert op.snapshot()["phase"] == "done"


def test_each_socket_may_send_only_its_roles_messages(make_console: Any) -> None:
    console = make_console("EXP-1", episodes=1, report=False)
    settings = console.settings
    own = f"http://127.0.0.1:{settings.port}"
    base = f"ws://127.0.0.1:{settings.port}"
    wait_for(console.operator, lambda s: s["prompt"] is not None)

    def reply(socket: Any, message: dict[str, Any]) -> dict[str, Any]:
        socket.send(json.dumps(message))
        for _ in range(20):
            answer: dict[str, Any] = json.loads(socket.recv(timeout=10))
            if answer["type"] != "state":
                return answer
        raise AssertionError("no reply")

    with connect(f"{base}/ws?token={settings.token}", origin=own, open_timeout=10) as page:  # type: ignore[arg-type]
        first = json.loads(page.recv(timeout=10))
        assert "experiment" not in first["state"] and first["state"]["briefing"]
        assert reply(page, {"type": "hello", "client": "participant-tab-1"})["type"] == "accepted"
        refused = reply(page, {"type": "pause"})
        assert refused["reason"] == "only the experimenter's dashboard can send 'pause'"
        assert not console.operator.snapshot()["paused"]
    dashboard_url = f"{base}/ws/experimenter?token={settings.experimenter_token}"
    with connect(dashboard_url, origin=own, open_timeout=10) as dashboard:  # type: ignore[arg-type]
        first = json.loads(dashboard.recv(timeout=10))
        assert first["state"]["experiment"] == "EXP-1" and "you" not in first
        assert first["control"]["tabs"] == 0  # a dashboard is not a participant's tab
        refused = reply(dashboard, {"type": "signals", "prompt": 1, "rating": 1})
        assert refused["reason"].startswith("the dashboard does not send 'signals'")
        assert reply(dashboard, {"type": "pause"}) == {"type": "accepted", "request": "pause"}
        assert console.operator.snapshot()["paused"]
        assert reply(dashboard, {"type": "resume"})["type"] == "accepted"
    blind = f"{base}/ws/experimenter?token={settings.token}"  # the participant's token
    with (
        connect(blind, origin=own, open_timeout=10) as socket,
        pytest.raises(ConnectionClosed) as closed,
    ):  # type: ignore[arg-type]
        socket.recv(timeout=10)
    assert closed.value.rcvd is not None and closed.value.rcvd.code == 1008
    assert closed.value.rcvd.reason == "experimenter token missing or wrong"


def test_a_replay_asked_during_the_last_move_is_carried_out_and_racing_answers_are_refused() -> (
    None
):
    from shared_autonomy.channels import Signals
    from shared_autonomy.env import load_layout
    from shared_autonomy.operators import EpisodeInterrupted, EpisodeStart

    layout = load_layout("lab")
    op = WebOperator(layout, poll_s=0.01, procedure=ProcedureConfig(gate="participant"))
    start = EpisodeStart("EXP-1", 0, 7, layout.objects, layout.storage)
    op.begin_episode(start)
    assert op.replay_episode() is None  # asked while the robot makes the episode's last move
    assert op.submit(1, Signals(rating=1)).startswith("no prompt is open")  # type: ignore[union-attr]
    with pytest.raises(EpisodeInterrupted) as raised:
        op.end_episode(True)
    assert raised.value.kind == "replay"
    begun = threading.Thread(target=op.begin_episode, args=(start,), daemon=True)
    begun.start()  # with a gate, the replay waits until the scene is reset
    gate = wait_for(op, lambda s: s["phase"] == "gate")
    assert gate["message"] == (
        "Episode 1 starts again from its first step. Press Continue when the scene is reset."
    )
    assert not gate["in_episode"] and op.replay_episode().startswith("no episode is under way")  # type: ignore[union-attr]
    assert op.press("Continue") is None
    begun.join(10)
    state = op.snapshot()
    assert state["in_episode"] and state["notice"].startswith("Episode 1 starts again")
    assert op.end_episode_now() is None
    op.end_episode(False)  # an End asked at the last move is moot: the episode ended anyway
    assert not op.snapshot()["in_episode"]


def test_the_participant_never_reads_the_experimenters_message_in_hints_or_refusals() -> None:
    from shared_autonomy.console.page_state import blinded
    from shared_autonomy.env import load_layout

    op = WebOperator(load_layout("lab"), poll_s=0.01)
    secret = "the study stopped: KeyError: 'EXP-4 SHFT posterior' in /srv/study-report"
    op.set_phase("error", secret)
    view = blinded(op.snapshot())
    hints = {b["hint"] for b in view["buttons"].values()}
    assert hints == {"The session has stopped: please call the experimenter."}
    assert secret not in (op.press("Good") or "") and secret not in (op.proceed() or "")
    assert op.snapshot()["message"] == secret  # the dashboard reads it whole
