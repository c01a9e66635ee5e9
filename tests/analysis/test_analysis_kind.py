"""``analyze --kind``: a study with real people and simulated participants, analysed apart.

The database is a small simulated study whose last three participants are then marked as
people (``participant.kind = 'human'``, their answers not synthetic), as `serve` records them:
what is tested is the selection, and `serve`'s recording has its own tests (tests/console,
tests/calibration/test_from_db.py).
"""

from __future__ import annotations

import sqlite3
from contextlib import closing
from pathlib import Path

import pandas as pd
import pytest

from shared_autonomy.analysis import AnalysisConfig, compute_stats, load_study
from shared_autonomy.cli import main
from shared_autonomy.errors import ConfigError
from shared_autonomy.store import export_study
from shared_autonomy.study import StudyConfig, run_study

PEOPLE = ("P04", "P05", "P06")
SIMULATED = ("P01", "P02", "P03")
SETTINGS = AnalysisConfig(lh_steps=(0, 1))


@pytest.fixture(scope="module")
def mixed(tmp_path_factory: pytest.TempPathFactory) -> Path:
    db = tmp_path_factory.mktemp("mixed") / "study.sqlite"
    config = StudyConfig(experiments=("EXP-1", "EXP-5"), participants=6, episodes=2, seed=5)
    run_study(config, db)
    marks = ",".join("?" * len(PEOPLE))
    with closing(sqlite3.connect(db)) as con, con:
        con.execute(f"UPDATE participant SET kind = 'human' WHERE name IN ({marks})", PEOPLE)
        con.execute(
            "UPDATE questionnaire SET synthetic = 0 WHERE run_id IN (SELECT run.id FROM run "
            f"JOIN participant ON participant.id = run.participant_id WHERE name IN ({marks}))",
            PEOPLE,
        )
    return db


def _everywhere(data: object, names: tuple[str, ...]) -> None:
    for frame in (data.episodes, data.steps, data.questionnaire):  # type: ignore[attr-defined]
        assert set(frame["participant"]) == set(names)


def test_everyone_is_pooled_by_default_and_the_message_names_the_fix(mixed: Path) -> None:
    data = load_study(mixed)
    _everywhere(data, SIMULATED + PEOPLE)
    stats = compute_stats(data, SETTINGS)
    assert any("mixes" in m and "--kind human" in m for m in stats.messages)
    assert "participants analysed" not in data.settings


@pytest.mark.parametrize(
    ("kind", "names", "said"),
    [
        ("human", PEOPLE, "real people (human) only: 3, 3 left out"),
        ("simulated", SIMULATED, "simulated only: 3, 3 left out"),
    ],
)
def test_one_kind_is_kept_in_every_frame(
    mixed: Path, tmp_path: Path, kind: str, names: tuple[str, ...], said: str
) -> None:
    data = load_study(mixed, kind=kind)
    _everywhere(data, names)
    assert data.settings["participants analysed"] == said
    assert data.settings["seed"] == 5  # the study's own settings are kept beside it
    stats = compute_stats(data, SETTINGS)
    assert stats.participants == names
    assert not any("mixes" in m for m in stats.messages)
    assert stats.likert is not None and stats.likert.synthetic is (kind == "simulated")
    export_study(mixed, tmp_path / "export")
    exported = load_study(tmp_path / "export", kind=kind)
    assert exported.settings["participants analysed"] == said
    columns = ["participant", "experiment", "lh_step", "satisfaction", "override_rate"]
    pd.testing.assert_frame_equal(
        exported.episodes[columns].reset_index(drop=True),
        data.episodes[columns].reset_index(drop=True),
        check_dtype=False,
    )


def test_the_cli_analyses_one_kind(
    mixed: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "people"
    code = main(["analyze", str(mixed), "--kind", "human", "--lh-steps", "0,1", "--out", str(out)])
    assert code == 0
    printed = capsys.readouterr().out
    assert "analysed 3 participants × 2 experiments" in printed and "mixes" not in printed
    assert "participants analysed" in (out / "report.html").read_text(encoding="utf-8")


def test_a_kind_the_study_does_not_have_is_refused_before_anything_is_written(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    db = tmp_path / "study.sqlite"
    run_study(StudyConfig(experiments=("EXP-5",), participants=2, episodes=1, seed=0), db)
    out = tmp_path / "report"
    code = main(["analyze", str(db), "--kind", "human", "--lh-steps", "0", "--out", str(out)])
    assert code == 2
    err = capsys.readouterr().err
    assert "--kind human" in err and "no human participant" in err and "simulated" in err
    assert not out.exists()


def test_an_episode_csv_needs_a_kind_column(tmp_path: Path, mixed: Path) -> None:
    export_study(mixed, tmp_path / "export")
    episodes = pd.read_csv(tmp_path / "export" / "episodes.csv")
    plain = tmp_path / "episodes.csv"
    episodes.to_csv(plain, index=False)
    with pytest.raises(ConfigError, match="no 'participant_kind' column"):
        load_study(plain, kind="human")
    kinds = pd.read_csv(tmp_path / "export" / "runs.csv")[["participant", "participant_kind"]]
    episodes.merge(kinds.drop_duplicates(), on="participant").to_csv(plain, index=False)
    assert load_study(plain, kind="human").participants == PEOPLE
    with pytest.raises(ConfigError, match="--kind 'people' is not one of human, simulated"):
        load_study(plain, kind="people")
