"""A real person's name and a simulated participant's are never one participant row: the
simulator would play the person's runs, or the person would find the simulator's done."""

from __future__ import annotations

import sqlite3
from contextlib import closing
from pathlib import Path

import pytest

from shared_autonomy.cli import main
from shared_autonomy.errors import ConfigError
from shared_autonomy.study import StudyConfig
from shared_autonomy.study.runner import prepare_human, prepare_study

CONFIG = StudyConfig(experiments=("EXP-1",), participants=3, episodes=1, seed=0)


def _participants(db: Path) -> list[tuple[str, str]]:
    with closing(sqlite3.connect(db)) as con:
        return con.execute("SELECT name, kind FROM participant ORDER BY id").fetchall()


def test_a_person_cannot_take_a_simulated_participants_name(tmp_path: Path) -> None:
    db = tmp_path / "study.sqlite"
    store, _, _ = prepare_study(CONFIG, db)
    store.close()
    before = _participants(db)
    with pytest.raises(ConfigError, match=r"'P01' is a simulated participant.*--participant H01"):
        prepare_human(CONFIG, db, "P01")
    assert _participants(db) == before
    store, _, specs = prepare_human(CONFIG, db, "H01")
    store.close()
    assert _participants(db)[-1] == ("H01", "human") and specs


def test_the_simulated_study_refuses_a_database_with_a_person_of_its_names(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    db = tmp_path / "study.sqlite"
    store, _, _ = prepare_human(CONFIG, db, "P02")
    store.close()
    before = _participants(db)
    with pytest.raises(ConfigError, match=r"'P02' would share its name with a real person"):
        prepare_study(CONFIG, db)
    assert _participants(db) == before == [("P02", "human")]  # P01 was not added either
    code = main(
        ["study", "--experiments", "1", "--participants", "3", "--episodes", "1", "--db", str(db)]
    )
    assert code == 2
    assert "would share its name" in capsys.readouterr().err
    assert _participants(db) == before
