"""A practice block (``[procedure] practice``): a real participant's first episodes, with the
channels of ``practice_experiment``, recorded as the run ``practice`` and left out of the
analysis; no questionnaire."""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest
from console_kit import api_state, choose_press, lab_study

from shared_autonomy.analysis import analyze, load_study
from shared_autonomy.errors import ConfigError
from shared_autonomy.operators import ScriptedOperator
from shared_autonomy.store import export_study, read_study_frames
from shared_autonomy.study.procedure import ProcedureConfig
from shared_autonomy.study.runner import execute_run, prepare_human

ANSWERS = {1: 5, 2: 5, 3: 5, 4: 5, 5: 5}


@pytest.mark.parametrize(
    ("values", "message"),
    [
        ({"practice": -1}, "[procedure] field 'practice' = -1 must be a number of episodes"),
        ({"practice": 1.5}, "[procedure] field 'practice' = 1.5 must be a number of episodes"),
        ({"practice_experiment": "EXP-9"}, "[procedure] field 'practice_experiment': "),
    ],
)
def test_a_bad_practice_setting_names_the_field(values: dict[str, Any], message: str) -> None:
    with pytest.raises(ConfigError) as raised:
        ProcedureConfig(**values)
    assert str(raised.value).startswith(message)


def test_the_practice_block_is_recorded_first_and_left_out_of_the_analysis(
    policy_file: str, tmp_path: Path
) -> None:
    db = tmp_path / "study.sqlite"
    config = replace(
        lab_study(policy_file, ("EXP-1", "EXP-2"), episodes=2),
        procedure=ProcedureConfig(practice=3, practice_experiment="EXP-4"),
    )
    store, _, specs = prepare_human(config, db, "H08")
    store.close()
    assert [s.experiment for s in specs] == ["practice", "EXP-1", "EXP-2"]
    assert specs[0].protocol == "EXP-4" and specs[0].episodes == 3 and specs[1].episodes == 2
    asked = []
    for spec in specs:
        execute_run(spec, operator=ScriptedOperator(), questionnaire=lambda s: asked.append(
            s.experiment) or ANSWERS)  # fmt: skip
    assert asked == ["EXP-1", "EXP-2"]  # no questionnaire after practice
    frames = read_study_frames(str(db))
    runs = frames["runs"].set_index("experiment")
    assert runs.loc["practice", "position"] == -1 and runs.loc["practice", "status"] == "done"
    episodes = frames["episodes"]
    assert list(episodes[episodes.experiment == "practice"].lh_step) == [0, 1, 2]
    assert "practice" not in set(frames["questionnaire"].experiment)
    data = load_study(str(db))
    assert data.experiments == ("EXP-1", "EXP-2")
    assert "practice" not in set(data.episodes.experiment)
    assert data.steps is not None and "practice" not in set(data.steps.experiment)
    export_study(db, tmp_path / "export")  # recorded in the export
    assert "practice" in (tmp_path / "export" / "episodes.csv").read_text()
    assert load_study(str(tmp_path / "export")).experiments == ("EXP-1", "EXP-2")
    episodes_csv = str(tmp_path / "export" / "episodes.csv")  # the metrics alone, too
    assert load_study(episodes_csv).experiments == ("EXP-1", "EXP-2")
    analyze(data, tmp_path / "report")
    store, _, again = prepare_human(config, db, "H08")  # resumed: the same runs, all done
    store.close()
    assert [s.run_id for s in again] == [s.run_id for s in specs]


def test_the_console_runs_the_practice_block_before_the_first_experiment(
    make_console: Any,
) -> None:
    console = make_console("EXP-2", episodes=1, procedure=ProcedureConfig(practice=1), report=False)
    deadline = time.monotonic() + 60
    seen: list[tuple[str, str]] = []
    while True:
        state = api_state(console)
        if state["prompt"] is not None:
            seen.append((state["progress"]["experiment"], state["experiment"]))
            console.operator.press(choose_press(state))  # refused if the prompt moved on
        elif state["phase"] == "questionnaire":
            run = state["questionnaire"]["run"]
            assert console.operator.submit_questionnaire(run, list(ANSWERS.values())) is None
        elif state["phase"] == "done":
            break
        assert time.monotonic() < deadline, state
        time.sleep(0.01)
    assert seen[0] == ("practice", "EXP-5") and seen[-1] == ("EXP-2", "EXP-2")
    frames = read_study_frames(str(console.specs[0].db))
    assert set(frames["runs"].experiment) == {"practice", "EXP-2"}
    assert list(frames["questionnaire"].experiment.unique()) == ["EXP-2"]
