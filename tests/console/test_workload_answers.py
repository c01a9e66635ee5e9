"""The raw NASA-TLX and a comment after each experiment (``[procedure] tlx``, ``comment``):
asked on the page, refused when malformed, stored beside Table 3, exported and analysed."""

from __future__ import annotations

import threading
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest
from console_kit import lab_study, open_console, page_state, press

from shared_autonomy.analysis import analyze, load_study
from shared_autonomy.console import RunInfo, WebOperator
from shared_autonomy.console.protocol import parse_message
from shared_autonomy.env import load_layout
from shared_autonomy.errors import ConfigError
from shared_autonomy.operators import ScriptedOperator
from shared_autonomy.store import export_study, read_study_frames
from shared_autonomy.study.procedure import ProcedureConfig
from shared_autonomy.study.questionnaire import ITEMS
from shared_autonomy.study.runner import execute_run, prepare_human
from shared_autonomy.study.workload import TLX_SCALES, Answers

TLX = [60, 10, 45, 30, 55, 20]
SCORES = [6, 5, 7, 4, 2]


def asked(op: WebOperator) -> tuple[threading.Thread, list[Any]]:
    """The runner's side: ``ask_questionnaire`` waiting in a thread."""
    got: list[Any] = []
    spec = SimpleNamespace(run_id=3, experiment="EXP-2", config=SimpleNamespace(episodes=1))
    op.begin_run(RunInfo(3, "EXP-2", 0, 1, 1, True))
    thread = threading.Thread(target=lambda: got.append(op.ask_questionnaire(spec)), daemon=True)
    thread.start()
    deadline = time.monotonic() + 10
    while op.snapshot()["questionnaire"] is None:
        assert time.monotonic() < deadline
        time.sleep(0.002)
    return thread, got


def test_the_questionnaire_shows_the_tlx_and_the_comment_box_when_the_study_asks() -> None:
    plain = WebOperator(load_layout("lab"), poll_s=0.01)
    thread, got = asked(plain)
    state = plain.snapshot()["questionnaire"]
    assert state["tlx"] is None and state["comment"] is False
    assert plain.submit_questionnaire(3, SCORES, tlx=TLX) == (
        "this study does not ask the workload scales: send the Table-3 scores only"
    )
    assert plain.submit_questionnaire(3, SCORES, comment="hi") == (
        "this study does not ask for a comment: send the scores only"
    )
    assert plain.submit_questionnaire(3, SCORES) is None
    thread.join(10)
    assert got == [Answers(dict(zip(sorted(ITEMS), SCORES, strict=True)), None, None)]

    op = WebOperator(
        load_layout("lab"), poll_s=0.01, procedure=ProcedureConfig(tlx=True, comment=True)
    )
    thread, got = asked(op)
    state = op.snapshot()["questionnaire"]
    assert [s["scale"] for s in state["tlx"]] == list(TLX_SCALES)
    assert state["tlx"][3]["low"] == "Perfect" and state["tlx"][3]["high"] == "Failure"
    assert state["comment"] is True and state["comment_max"] == 2000
    for tlx, comment, reason in (
        (None, "", "rate each of the 6 workload scales (mental, physical, temporal,"),
        ([50] * 5, "", "rate each of the 6 workload scales"),
        ([62, 10, 45, 30, 55, 20], "", "workload scale mental = 62: rate each of"),
        ([60, 10, 45, 30, 55, 105], "", "workload scale frustration = 105"),
        (TLX, "x" * 2001, "comment of 2001 characters is longer than 2000"),
        (TLX, "a\x00b", "comment holds a NUL character"),
    ):
        refused = op.submit_questionnaire(3, SCORES, tlx, comment)
        assert refused is not None and refused.startswith(reason), refused
    assert op.snapshot()["questionnaire"] is not None  # nothing was taken
    assert op.submit_questionnaire(3, SCORES, TLX, "The robot <b>hesitated</b>.") is None
    thread.join(10)
    answer = got[0]
    assert dict(answer.tlx) == dict(zip(TLX_SCALES, TLX, strict=True))
    assert answer.comment == "The robot <b>hesitated</b>."


def test_the_socket_message_carries_them_and_refuses_a_rating_off_the_grid() -> None:
    message = parse_message(
        '{"type": "questionnaire", "run": 2, "scores": [1, 2, 3, 4, 5], '
        '"tlx": [0, 5, 100, 50, 25, 95], "comment": "ok"}'
    )
    assert not isinstance(message, str) and message.tlx == [0, 5, 100, 50, 25, 95]
    refused = parse_message(
        '{"type": "questionnaire", "run": 2, "scores": [1, 2, 3, 4, 5], '
        '"tlx": [0, 5, 100, 50, 25, 97]}'
    )
    assert refused == (
        "field 'tlx' = [0, 5, 100, 50, 25, 97]: must be a multiple of 5 (one rating 0..100 in "
        "steps of 5 for each of mental, physical, temporal, performance, effort, frustration)"
    )


def test_answers_are_stored_exported_and_analysed_with_the_comments_escaped(
    policy_file: str, tmp_path: Path
) -> None:
    db = tmp_path / "study.sqlite"
    config = lab_study(policy_file, ("EXP-1", "EXP-2"), episodes=1)
    store, _, specs = prepare_human(config, db, "H03")
    store.close()
    loads = {"EXP-1": [80, 20, 60, 50, 70, 60], "EXP-2": [40, 10, 30, 20, 40, 10]}
    for spec in specs:
        answers = Answers(
            dict(zip(sorted(ITEMS), SCORES, strict=True)),
            dict(zip(TLX_SCALES, loads[spec.experiment], strict=True)),
            "<script>alert(1)</script> too slow" if spec.experiment == "EXP-1" else "",
        )
        execute_run(spec, operator=ScriptedOperator(), questionnaire=lambda _, a=answers: a)
    frames = read_study_frames(str(db))
    workload = frames["workload"]
    assert len(workload) == 12 and set(workload.scale) == set(TLX_SCALES)
    assert list(frames["comments"].text) == ["<script>alert(1)</script> too slow", ""]
    written = {p.name for p in export_study(db, tmp_path / "export")}
    assert {"workload.csv", "comments.csv"} <= written
    for source in (str(db), str(tmp_path / "export")):
        analysis = analyze(load_study(source), tmp_path / "report")
        summary = {w.experiment: w for w in analysis.stats.workload}
        assert summary["EXP-1"].raw_mean == pytest.approx(sum(loads["EXP-1"]) / 6)
        assert summary["EXP-2"].scales["mental"] == 40 and summary["EXP-2"].raw_sd is None
    page = (tmp_path / "report" / "report.html").read_text(encoding="utf-8")
    assert "&lt;script&gt;alert(1)&lt;/script&gt; too slow" in page and "<script>alert" not in page
    assert "Comments on EXP-1" in page and "Comments on EXP-2" not in page  # an empty comment
    assert (tmp_path / "report" / "workload.csv").exists()
    bad = Answers(dict(zip(sorted(ITEMS), SCORES, strict=True)), {"mental": 50}, None)
    store, _, again = prepare_human(lab_study(policy_file, ("EXP-3",)), tmp_path / "b.sqlite", "H")
    store.close()
    with pytest.raises(ConfigError, match="workload scale physical = None"):
        execute_run(again[0], operator=ScriptedOperator(), questionnaire=lambda _: bad)


def test_a_participant_rates_the_workload_and_comments_on_the_page(
    make_console: Any, new_page: Any
) -> None:
    console = make_console("EXP-1", procedure=ProcedureConfig(tlx=True, comment=True), report=False)
    page = new_page()
    state = open_console(page, console)
    while state["phase"] == "prompt":
        state = press(page, "Continue")
    page.wait_for_function("() => window.saConsole.state.phase === 'questionnaire'")
    submit = page.get_by_role("button", name="Submit answers")
    for item, score in zip(sorted(ITEMS), SCORES, strict=True):
        group = page.get_by_role("group", name=f"{item}. {ITEMS[item]}")
        group.get_by_label(str(score), exact=True).check()
    assert submit.is_disabled()  # the sliders are not rated yet
    for (text, _, _), value in zip(TLX_SCALES.values(), TLX, strict=True):
        slider = page.get_by_role("slider", name=text)
        slider.fill(str(value))
    assert submit.is_enabled()
    page.get_by_label("Anything you would like to tell us about this part (optional):").fill(
        "Smooth, but it went right first."
    )
    submit.click()
    page.wait_for_function("() => window.saConsole.state.phase === 'done'", timeout=120_000)
    assert page_state(page)["questionnaire"] is None
    frames = read_study_frames(str(console.specs[0].db))
    stored = dict(zip(frames["workload"].scale, frames["workload"].score, strict=True))
    assert stored == dict(zip(TLX_SCALES, TLX, strict=True))
    assert list(frames["comments"].text) == ["Smooth, but it went right first."]
