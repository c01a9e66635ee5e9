"""Response times: every prompt of a real participant timed, stored with its step record,
added to an older database, and summarised per experiment by the analysis."""

from __future__ import annotations

import sqlite3
import time
from pathlib import Path

import numpy as np
import pytest
from console_kit import lab_study

from shared_autonomy.analysis import analyze, load_study
from shared_autonomy.channels import EXPERIMENTS, Moment, Prompt, Signals
from shared_autonomy.env import FellerBuncherEnv
from shared_autonomy.operators.base import EpisodeStart
from shared_autonomy.session import Session, UniformPolicy
from shared_autonomy.store import StudyStore, read_study_frames
from shared_autonomy.study.runner import execute_run, prepare_human
from shared_autonomy.transitions import Source

DELAY = {Moment.PLAN_START: 0.03, Moment.PROPOSAL: 0.01, Moment.AFTER_OVERRIDE: 0.05}


class Slow:
    """Overrides the first proposal of every step, then gives its own action; takes DELAY."""

    def begin_episode(self, start: EpisodeStart) -> None:
        pass

    def end_episode(self, success: bool) -> None:
        pass

    def respond(self, prompt: Prompt) -> Signals:
        time.sleep(DELAY[prompt.moment])
        if prompt.moment is Moment.PROPOSAL and prompt.allowed.override and not prompt.overridden:
            return Signals(override=True, rating=-1)
        if prompt.moment is Moment.AFTER_OVERRIDE:
            free = [a for a in range(4) if prompt.world.mask[a] and a not in prompt.overridden]
            return Signals(direct_action=free[0])
        return Signals(rating=1) if prompt.moment is Moment.PROPOSAL else Signals()


def test_each_record_carries_the_time_of_the_prompt_that_made_it() -> None:
    session = Session(FellerBuncherEnv(layout="lab"), UniformPolicy(), Slow(), EXPERIMENTS["EXP-5"])
    session.reset(seed=3)
    before = time.time()
    records = session.step()
    assert [r.source for r in records] == [Source.OVERRIDDEN, Source.HUMAN]
    overridden, human = session.last_timings
    assert overridden is not None and human is not None
    assert overridden.decision_s >= DELAY[Moment.PROPOSAL]
    assert human.decision_s >= DELAY[Moment.AFTER_OVERRIDE]
    # The plan-start prompt opened the step: its time goes with the step's first record.
    assert overridden.plan_decision_s is not None
    assert overridden.plan_decision_s >= DELAY[Moment.PLAN_START]
    assert human.plan_decision_s is None
    assert before <= overridden.shown_wall <= human.shown_wall <= time.time()
    assert 0 <= overridden.shown_s < human.shown_s
    session.step()
    assert len(session.timings) == len(session.transitions)
    session.reset(seed=4)
    assert session.timings == []


def test_a_persons_steps_store_their_decision_times_and_the_analysis_sums_them_up(
    policy_file: str, tmp_path: Path
) -> None:
    db = tmp_path / "study.sqlite"
    config = lab_study(policy_file, ("EXP-3", "EXP-5"), episodes=2)
    store, _, specs = prepare_human(config, db, "H05")
    store.close()
    for spec in specs:
        execute_run(spec, operator=Slow(), questionnaire=lambda _: {1: 5, 2: 5, 3: 5, 4: 5, 5: 5})
    steps = read_study_frames(str(db))["steps"]
    assert steps["decision_s"].notna().all() and steps["shown_wall"].notna().all()
    human = steps[steps.source == "human"]
    assert (human["decision_s"] >= DELAY[Moment.AFTER_OVERRIDE]).all()
    exp5 = steps[steps.experiment == "EXP-5"]
    assert (
        exp5["plan_decision_s"].notna().any()
        and steps[steps.experiment == "EXP-3"]["plan_decision_s"].isna().all()
    )  # EXP-3 has no plan-start window
    analysis = analyze(load_study(str(db)), tmp_path / "report")
    times = {t.experiment: t for t in analysis.stats.decision_times}
    assert list(times) == ["EXP-3", "EXP-5"]
    for name, t in times.items():
        rows = steps[steps.experiment == name]["decision_s"]
        assert t.answers == len(rows) and t.participants == 1
        assert t.median_s == pytest.approx(float(np.median(rows)))
    assert times["EXP-5"].plan_median_s is not None and times["EXP-3"].plan_median_s is None
    assert (tmp_path / "report" / "decision_times.csv").exists()
    assert "Decision times (real participants)" in (tmp_path / "report" / "tables.md").read_text()
    assert "Decision times</h2><p>How long" in (tmp_path / "report" / "report.html").read_text()


def test_a_database_written_before_the_times_gets_empty_columns_and_keeps_its_steps(
    policy_file: str, tmp_path: Path
) -> None:
    db = tmp_path / "old.sqlite"
    config = lab_study(policy_file, ("EXP-1",), episodes=1)
    store, _, specs = prepare_human(config, db, "H06")
    store.close()
    execute_run(specs[0], operator=Slow(), questionnaire=lambda _: {1: 5, 2: 5, 3: 5, 4: 5, 5: 5})
    with sqlite3.connect(db) as connection:
        count = connection.execute("SELECT COUNT(*) FROM step").fetchone()[0]
        for column in ("shown_wall", "shown_s", "decision_s", "plan_decision_s"):
            connection.execute(f"ALTER TABLE step DROP COLUMN {column}")
    steps = read_study_frames(str(db))["steps"]  # read as it is: no time columns
    assert len(steps) == count and "decision_s" not in steps.columns
    StudyStore(db).close()  # opened to write: the columns are added, empty
    with sqlite3.connect(db) as connection:
        rows = connection.execute("SELECT COUNT(*), COUNT(decision_s) FROM step").fetchone()
    assert rows == (count, 0)


def test_a_simulated_participant_has_no_decision_times(tmp_path: Path, policy_file: str) -> None:
    from shared_autonomy.study.runner import prepare_study

    db = tmp_path / "sim.sqlite"
    config = lab_study(policy_file, ("EXP-5",), episodes=1)
    store, _, specs = prepare_study(config, db)
    store.close()
    execute_run(specs[0], operator=specs[0].participant.operator())  # step by step, even
    assert read_study_frames(str(db))["steps"]["decision_s"].isna().all()
    analysis = analyze(load_study(str(db)), tmp_path / "report")
    assert analysis.stats.decision_times == ()
