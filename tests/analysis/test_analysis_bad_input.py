"""Bad analysis input ends in a message naming it (exit 2), never a traceback."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import pandas as pd
import pytest

from shared_autonomy.cli import main


def _episodes(**column: object) -> pd.DataFrame:
    rows = [
        {"participant": p, "experiment": e, "lh_step": step, "satisfaction": 0.4 + 0.1 * k,
         "override_rate": 0.05, "task_return": 1.0 + k, "episode_length": 30 - k}
        for k, p in enumerate(("P1", "P2", "P3"))
        for e in ("EXP-1", "EXP-5")
        for step in (1, 9)
    ]  # fmt: skip
    frame = pd.DataFrame(rows)
    for name, value in column.items():
        frame[name] = value
    return frame


@pytest.mark.parametrize(
    ("column", "message"),
    [
        ({"satisfaction": float("inf")}, "satisfaction = inf in row 0: give a finite number"),
        ({"lh_step": -1}, "lh_step = -1 in row 0: LH steps count from 0"),
    ],
)
def test_non_finite_metrics_and_negative_lh_steps_are_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], column: dict[str, object], message: str
) -> None:
    path = tmp_path / "episodes.csv"
    _episodes(**column).to_csv(path, index=False)
    assert main(["analyze", str(path), "--out", str(tmp_path / "out")]) == 2
    assert message in capsys.readouterr().err


def test_a_metric_without_any_value_is_reported_untestable(tmp_path: Path) -> None:
    path = tmp_path / "episodes.csv"
    _episodes(satisfaction=float("nan")).to_csv(path, index=False)
    assert main(["analyze", str(path), "--out", str(tmp_path / "out")]) == 0
    assert "no values in these cells" in (tmp_path / "out" / "stats.json").read_text()


def test_a_file_that_is_not_a_database_is_named(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    text = tmp_path / "study.sqlite"
    text.write_text("hello")
    assert main(["analyze", str(text), "--out", str(tmp_path / "out")]) == 2
    assert "is not a study database" in capsys.readouterr().err
    assert text.read_text() == "hello"


def _write(tmp_path: Path, frame: pd.DataFrame, name: str = "episodes.csv") -> str:
    path = tmp_path / name
    frame.to_csv(path, index=False)
    return str(path)


@pytest.mark.parametrize(
    ("column", "message"),
    [
        ("participant", "episode metrics of .*: participant is empty in row 2"),
        ("experiment", "episode metrics of .*: experiment is empty in row 2"),
    ],
)
def test_an_empty_name_is_refused_not_read_as_nan(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], column: str, message: str
) -> None:
    """A blank participant became a participant 'nan'; a blank experiment a traceback."""
    frame = _episodes()
    frame[column] = frame[column].astype(object)
    frame.loc[2, column] = None
    assert main(["analyze", _write(tmp_path, frame), "--out", str(tmp_path / "out")]) == 2
    assert re.search(message, capsys.readouterr().err)
    assert not (tmp_path / "out").exists()


def _answers(rows: list[tuple[str, str, object, object]]) -> pd.DataFrame:
    return pd.DataFrame(rows, columns=["participant", "experiment", "item", "score"])


@pytest.mark.parametrize(
    ("answers", "message"),
    [
        (
            [("P1", "EXP-1", 1, 5), ("P1", "EXP-1", None, 4)],
            "questionnaire answers of .*: item is empty in row 1",
        ),
        (  # averaged, they moved Cronbach's alpha without a word
            [("P1", "EXP-1", 1, 5), ("P1", "EXP-1", 1, 1)],
            r"2 rows for the same \(participant, experiment, item\), e\.g\. \(P1, EXP-1, 1\)",
        ),
    ],
)
def test_blank_and_repeated_answers_are_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], answers: list[Any], message: str
) -> None:
    episodes = _write(tmp_path, _episodes())
    questionnaire = _write(tmp_path, _answers(answers), "answers.csv")
    command = ["analyze", episodes, "--questionnaire", questionnaire, "--out", str(tmp_path / "o")]
    assert main(command) == 2
    assert re.search(message, capsys.readouterr().err)


def test_an_experiment_listed_twice_in_study_json_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = tmp_path / "export"
    folder.mkdir()
    _episodes().to_csv(folder / "episodes.csv", index=False)
    (folder / "study.json").write_text('{"experiments": ["EXP-1", "EXP-1", "EXP-5"]}')
    assert main(["analyze", str(folder), "--out", str(tmp_path / "out")]) == 2
    assert "experiment 'EXP-1' is listed twice in the experiment order" in capsys.readouterr().err


def test_lh_steps_the_study_does_not_have_are_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """It wrote an empty analysis (header-less CSVs) and exited 0."""
    command = ["analyze", _write(tmp_path, _episodes()), "--out", str(tmp_path / "out")]
    assert main([*command, "--lh-steps", "20"]) == 2
    assert "--lh-steps 20: the study has none of them (its LH steps are 1, 9)" in (
        capsys.readouterr().err
    )
    assert not (tmp_path / "out").exists()
