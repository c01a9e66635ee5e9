"""The study runner's human path: a given operator, real questionnaire answers, kind human."""

from __future__ import annotations

import stat
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from console_kit import Interrupted, StopsAfter, api_state, lab_study

from shared_autonomy.channels import Moment, Signals
from shared_autonomy.console import Console
from shared_autonomy.console.launch import stored_token, token_file
from shared_autonomy.errors import ConfigError
from shared_autonomy.operators import ScriptedOperator
from shared_autonomy.store import StudyStore, read_study_frames
from shared_autonomy.study.runner import (
    HUMAN_KEY_BASE,
    HumanParticipant,
    execute_run,
    human_key,
    prepare_human,
)


def test_a_human_run_is_stored_like_a_simulated_one_with_real_answers(
    policy_file: str, tmp_path: Path
) -> None:
    db = tmp_path / "study.sqlite"
    config = lab_study(policy_file, ("EXP-3",), episodes=2)
    store, _, specs = prepare_human(config, db, "  H07 ")
    store.close()
    assert [s.experiment for s in specs] == ["EXP-3"]
    assert specs[0].participant == HumanParticipant("H07", human_key("H07"))
    asked: list[int] = []

    def answers(spec: object) -> dict[int, int]:
        asked.append(spec.run_id)  # type: ignore[attr-defined]
        return {1: 7, 2: 6, 3: 5, 4: 4, 5: 3}

    script = [Signals(rating=1), Signals(override=True, rating=-1)] * 3
    operator = ScriptedOperator(script, moments=[Moment.PROPOSAL])
    summary = execute_run(specs[0], operator=operator, questionnaire=answers)
    assert summary.episodes == 2 and asked == [specs[0].run_id]
    frames = read_study_frames(str(db))
    q = frames["questionnaire"].sort_values("item")
    assert list(q.score) == [7, 6, 5, 4, 3] and set(q.synthetic) == {False}
    counts = StudyStore(db).counts()
    assert counts["participant"] == 1 and counts["episode"] == 2 and counts["update"] == 2
    with StudyStore(db).session() as s:
        from sqlalchemy import select

        from shared_autonomy.store import schema

        kind = s.scalars(select(schema.Participant.kind)).one()
    assert kind == "human"
    # The same name finds the same participant and runs; a done run is not run again.
    store, _, again = prepare_human(config, db, "H07")
    store.close()
    assert [s.run_id for s in again] == [s.run_id for s in specs]
    assert execute_run(again[0], operator=ScriptedOperator(), questionnaire=answers).episodes == 0


def test_a_human_needs_the_console_operator_and_sane_answers(
    policy_file: str, tmp_path: Path
) -> None:
    config = lab_study(policy_file, ("EXP-1",), episodes=1)
    store, _, specs = prepare_human(config, tmp_path / "a.sqlite", "H01")
    store.close()
    with pytest.raises(ConfigError, match="execute_run needs operator="):
        execute_run(specs[0])
    with pytest.raises(ConfigError, match=r"questionnaire item 3 = 9 must be 1\.\.7"):
        execute_run(
            specs[0],
            operator=ScriptedOperator(),
            questionnaire=lambda _: {1: 4, 2: 4, 3: 9, 4: 4, 5: 4},
        )
    with pytest.raises(ConfigError, match=r"name items \[1, 2\]; answer items \[1, 2, 3, 4, 5\]"):
        execute_run(specs[0], operator=ScriptedOperator(), questionnaire=lambda _: {1: 4, 2: 4})
    with pytest.raises(ConfigError, match="--participant ' ' must be a name"):
        prepare_human(config, tmp_path / "b.sqlite", " ")


def test_human_keys_are_stable_and_apart_from_simulated_indices() -> None:
    assert human_key("123456789") == HUMAN_KEY_BASE + 0xCBF43926  # CRC-32's check value
    assert human_key("H01") == human_key("H01") != human_key("H02")
    assert min(human_key(n) for n in ("A", "B", "H01")) >= HUMAN_KEY_BASE


def test_a_report_left_by_an_earlier_session_is_not_offered(
    make_console: Callable[..., Console], tmp_path: Path
) -> None:
    """Each database has its own report folder, and the page links a report only once this
    console has written it: the previous participant's report is never shown."""
    db = tmp_path / "lab" / "study.sqlite"
    stale = tmp_path / "lab" / "study-report" / "report.html"
    stale.parent.mkdir(parents=True)
    stale.write_text("<html>another participant's report</html>", encoding="utf-8")
    console = make_console("EXP-5", db=db)
    assert console.settings.report_dir == stale.parent
    assert api_state(console)["report"] is None


def test_a_replayed_episode_is_announced_on_the_page(
    make_console: Callable[..., Console], policy_file: str, tmp_path: Path
) -> None:
    db = tmp_path / "lab" / "study.sqlite"
    db.parent.mkdir()
    store, _, specs = prepare_human(lab_study(policy_file, ("EXP-5",), 1), db, "H01")
    store.close()
    with pytest.raises(Interrupted):  # three prompts answered, committed, then the stop
        execute_run(specs[0], operator=StopsAfter(3), questionnaire=lambda _: {})
    store = StudyStore(db)
    assert store.incomplete_lh_steps(specs[0].run_id) == [0]
    store.close()
    console = make_console("EXP-5", db=db)
    deadline = time.monotonic() + 60
    while not (state := api_state(console))["notice"] and time.monotonic() < deadline:
        time.sleep(0.05)
    assert state["notice"].startswith("Episode 1 was interrupted when the console stopped")
    assert state["lh_step"] == 0


def test_keep_token_reuses_one_token_per_database(
    make_console: Callable[..., Console], tmp_path: Path
) -> None:
    db = tmp_path / "lab" / "study.sqlite"
    first = stored_token(db)
    assert stored_token(db) == first and len(first) >= 16
    path = token_file(db)
    assert path == tmp_path / "lab" / "study.token"
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert stored_token(tmp_path / "other.sqlite") != first
    dashboard = stored_token(db, "experimenter")
    assert dashboard != first and stored_token(db, "experimenter") == dashboard
    assert token_file(db, "experimenter") == tmp_path / "lab" / "study.experimenter.token"
    console = make_console("EXP-5", db=db, token=first)
    assert console.settings.token == first and api_state(console)["participant"] == "H01"
