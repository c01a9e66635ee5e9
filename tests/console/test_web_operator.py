"""WebOperator with a real Session in a runner thread: blocking, refusals, counters, shutdown."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

import pytest

from shared_autonomy.channels import EXPERIMENTS, Signals
from shared_autonomy.console import ConsoleClosed, WebOperator
from shared_autonomy.env import FellerBuncherEnv, load_layout
from shared_autonomy.operators.base import EpisodeStart
from shared_autonomy.session import Session, UniformPolicy
from shared_autonomy.transitions import Source


def wait_for(op: WebOperator, condition: Callable[[dict[str, Any]], bool]) -> dict[str, Any]:
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        snapshot = op.snapshot()
        if condition(snapshot):
            return snapshot
        time.sleep(0.005)
    raise AssertionError(f"condition never held; last snapshot phase {op.snapshot()['phase']}")


class StepThread(threading.Thread):
    """Runs protocol steps of ``session`` until told how many, keeping what each returned."""

    def __init__(self, session: Session, steps: int) -> None:
        super().__init__(daemon=True)
        self.session, self.steps = session, steps
        self.records: list[list[Any]] = []
        self.error: BaseException | None = None

    def run(self) -> None:
        try:
            for _ in range(self.steps):
                self.records.append(self.session.step())
        except BaseException as error:
            self.error = error


def prompt_open(moment: str, after: int = 0) -> Callable[[dict[str, Any]], bool]:
    def check(s: dict[str, Any]) -> bool:
        return (
            s["prompt"] is not None
            and s["prompt"]["moment"] == moment
            and (s["prompt"]["id"] > after)
        )

    return check


@pytest.fixture
def exp5() -> tuple[Session, WebOperator, list[dict[str, Any]]]:
    layout = load_layout("lab")
    op = WebOperator(layout, participant="H01", poll_s=0.01)
    seen: list[dict[str, Any]] = []
    op.subscribe(seen.append)
    session = Session(FellerBuncherEnv(layout="lab"), UniformPolicy(), op, EXPERIMENTS["EXP-5"])
    session.reset(seed=0)
    return session, op, seen


def test_respond_waits_for_valid_signals_and_refuses_the_rest(
    exp5: tuple[Session, WebOperator, list[dict[str, Any]]],
) -> None:
    session, op, seen = exp5
    runner = StepThread(session, steps=1)
    runner.start()
    start = wait_for(op, prompt_open("plan_start"))
    pid = start["prompt"]["id"]
    assert start["world"]["cell"] == [0, 0] and start["world"]["mask"] == [True, True, True, False]
    assert start["counters"] == {
        "n_steps": 0,
        "n_overrides": 0,
        "n_positive": 0,
        "n_negative": 0,
        "n_direct": 0,
        "n_shown": 0,
    }
    # Refused: nothing is handed to the session, which keeps waiting on the same prompt.
    assert op.submit(pid, Signals(override=True)).startswith("an override is not allowed now")
    assert op.submit(pid, Signals(rating=1)).startswith("a rating is not allowed now")
    assert op.submit(pid, Signals(direct_action=3)) == (
        "direct action B is impermissible at cell [0, 0]: it leaves the band"
    )
    assert op.submit(pid + 1, Signals()).startswith(f"prompt {pid + 1} is not the open one")
    assert runner.is_alive() and op.snapshot()["prompt"]["id"] == pid
    assert op.submit(pid, Signals(direct_action=2)) is None  # Forward, as a plan hint
    again = op.submit(pid, Signals())  # the same answer twice is never taken twice
    assert again is not None
    assert again.startswith(("no prompt is open", f"prompt {pid} is not the open one"))

    proposal = wait_for(op, prompt_open("proposal", pid))
    assert proposal["prompt"]["shft"] and proposal["prompt"]["proposed_by"] == "shft"
    assert proposal["proposal"]["action"] == proposal["prompt"]["proposal"]
    assert op.submit(proposal["prompt"]["id"], Signals(direct_action=0)).startswith(
        "a direct action is not allowed now"
    )
    assert op.submit(proposal["prompt"]["id"], Signals(override=True, rating=-1)) is None

    after = wait_for(op, prompt_open("after_override", proposal["prompt"]["id"]))
    overridden = proposal["prompt"]["proposal"]
    assert after["prompt"]["overridden"] == [overridden]
    human = next(a for a in (0, 1, 2) if a != overridden)
    assert op.submit(after["prompt"]["id"], Signals(direct_action=human)) is None
    runner.join(30)
    assert runner.error is None

    records = runner.records[0]
    assert [t.source for t in records] == [Source.OVERRIDDEN, Source.HUMAN]
    assert records[0].action == overridden and records[0].rating == -1
    assert records[1].action == human
    result = session.result()
    counters = op.snapshot()["counters"]
    assert counters == {
        "n_steps": result.length,
        "n_overrides": result.n_overrides,
        "n_positive": result.n_positive,
        "n_negative": result.n_negative,
        "n_direct": result.n_direct,
        "n_shown": result.n_shown,
    }
    assert counters == {
        "n_steps": 2,
        "n_overrides": 1,
        "n_positive": 0,
        "n_negative": 1,
        "n_direct": 2,
        "n_shown": 1,
    }
    versions = [s["version"] for s in seen]
    assert versions == sorted(versions) and len(set(versions)) == len(versions)
    assert op.snapshot()["last_answer"] == ["Left", "Right", "Forward"][human]


def test_closing_the_console_ends_a_waiting_respond(
    exp5: tuple[Session, WebOperator, list[dict[str, Any]]],
) -> None:
    session, op, _ = exp5
    runner = StepThread(session, steps=1)
    runner.start()
    wait_for(op, prompt_open("plan_start"))
    op.close()
    runner.join(30)
    assert isinstance(runner.error, ConsoleClosed)
    assert session.transitions == []
    assert op.snapshot()["phase"] == "closed"
    assert op.submit(1, Signals()) == "the console is shutting down"


def test_questionnaire_waits_for_five_scores() -> None:
    from types import SimpleNamespace

    from shared_autonomy.study import StudyConfig

    op = WebOperator(load_layout("lab"), poll_s=0.01)
    spec = SimpleNamespace(run_id=7, experiment="EXP-2", config=StudyConfig(episodes=1))
    answers: list[Any] = []
    asking = threading.Thread(target=lambda: answers.append(op.ask_questionnaire(spec)))
    asking.start()
    shown = wait_for(op, lambda s: s["questionnaire"] is not None)
    assert shown["phase"] == "questionnaire" and shown["questionnaire"]["run"] == 7
    assert [i["item"] for i in shown["questionnaire"]["items"]] == [1, 2, 3, 4, 5]
    assert op.submit_questionnaire(8, [4] * 5).startswith("run 8 is not the run")
    assert op.submit_questionnaire(7, [4] * 4) == "answer each of the 5 items with a score 1..7"
    assert op.submit_questionnaire(7, [1, 2, 3, 4, 7]) is None
    asking.join(30)
    assert [dict(a.scores) for a in answers] == [{1: 1, 2: 2, 3: 3, 4: 4, 5: 7}]
    assert answers[0].tlx is None and answers[0].comment is None  # not asked in this study
    assert op.submit_questionnaire(7, [1, 2, 3, 4, 7]) == "no questionnaire is open"


def test_a_replayed_episode_carries_a_notice_until_it_ends() -> None:
    layout = load_layout("lab")
    op = WebOperator(layout)
    objects = tuple(tuple(o) for o in layout.objects)
    storage = tuple(layout.storage)

    def begin(lh_step: int) -> None:
        op.begin_episode(EpisodeStart("EXP-5", lh_step, 0, objects, storage))

    op.expect_replay([1])
    begin(0)
    assert op.snapshot()["notice"] == ""
    op.end_episode(True)
    world = op.snapshot()["world"]  # the episode ended at storage: no earlier cell's mask
    assert world["cell"] == list(layout.storage) and world["mask"] is None
    begin(1)
    assert op.snapshot()["notice"].startswith("Episode 2 was interrupted when the console stopped")
    op.end_episode(True)
    assert op.snapshot()["notice"] == ""
    begin(1)  # announced once: a later episode 2 (another run) is not a replay
    assert op.snapshot()["notice"] == ""
    op.close()


def test_an_end_during_a_step_takes_its_answers_out_of_the_counters() -> None:
    """The override answered at a step the experimenter then ends is not stored (the step is
    not complete): the counters showed it ("Overrides 1") beside an episode stored with 0."""
    layout = load_layout("lab")
    op = WebOperator(layout, participant="H01", poll_s=0.01)
    session = Session(FellerBuncherEnv(layout="lab"), UniformPolicy(), op, EXPERIMENTS["EXP-3"])
    session.reset(seed=0)
    runner = StepThread(session, steps=2)
    runner.start()
    first = wait_for(op, prompt_open("proposal"))
    assert op.submit(first["prompt"]["id"], Signals(rating=1)) is None  # a step kept
    second = wait_for(op, prompt_open("proposal", first["prompt"]["id"]))
    assert op.submit(second["prompt"]["id"], Signals(override=True, rating=-1)) is None
    during = wait_for(op, prompt_open("after_override"))
    assert during["counters"]["n_overrides"] == 1 and during["counters"]["n_shown"] == 2
    assert op.end_episode_now() is None
    runner.join(timeout=30)
    assert runner.error is not None and "ended the episode" in str(runner.error)
    kept = op.snapshot()["counters"]
    assert kept["n_overrides"] == 0 and kept["n_negative"] == 0
    assert kept["n_shown"] == 1 and kept["n_positive"] == 1 and kept["n_steps"] == 1
    assert len(session.transitions) == 1  # what the counters now say is what is kept
    op.close()
