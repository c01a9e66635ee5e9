"""A rejected long-horizon update is stored like any other: its losses are missing (NULL).

Its losses are NaN, which SQLite stores as NULL, and earlier versions declared those columns
NOT NULL: the episode could never be stored, so its run replayed the same failure on every
rerun and the study never finished. An older database is rebuilt to allow them when opened.
"""

from __future__ import annotations

import sqlite3
from contextlib import closing
from pathlib import Path

import pytest

from shared_autonomy.sppo import SPPOConfig
from shared_autonomy.sppo.config import UpdateRejectedWarning
from shared_autonomy.store import StudyStore, read_study_frames
from shared_autonomy.store.upgrade import NULLABLE_UPDATE_COLUMNS
from shared_autonomy.study import StudyConfig, prepare_study, run_study

pytestmark = pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")
"""numpy's, on the way to the non-finite loss that rejects the update."""

SMALL = StudyConfig(participants=1, episodes=3, experiments=("EXP-5",))
DIVERGING = SMALL.with_overrides(sppo=SPPOConfig(learning_rate=1e20))
"""A learning rate that makes every update's parameters non-finite: each is rejected."""


def _rows(db: Path, table: str) -> list[tuple[object, ...]]:
    with closing(sqlite3.connect(db)) as con:
        return con.execute(f'SELECT * FROM "{table}" ORDER BY id').fetchall()


def _not_null(db: Path) -> set[str]:
    with closing(sqlite3.connect(db)) as con:
        return {row[1] for row in con.execute('PRAGMA table_info("update")') if row[3]}


def test_a_study_whose_updates_are_rejected_finishes(tmp_path: Path) -> None:
    db = tmp_path / "study.sqlite"
    with pytest.warns(UpdateRejectedWarning):
        run_study(DIVERGING, db)
    updates = read_study_frames(db, steps=False)["updates"]
    assert len(updates) == 3 and not updates["accepted"].any()
    for column in NULLABLE_UPDATE_COLUMNS:
        assert updates[column].isna().all(), column
    store = StudyStore(db)
    assert store.run_status(1) == "done"
    store.close()


def _as_written_before(db: Path) -> None:
    """Declare the loss columns NOT NULL, as the ``update`` table of earlier versions did."""
    with closing(sqlite3.connect(db)) as con:
        (sql,) = con.execute("SELECT sql FROM sqlite_master WHERE name = 'update'").fetchone()
        for column in NULLABLE_UPDATE_COLUMNS:
            sql = sql.replace(f"{column} FLOAT,", f"{column} FLOAT NOT NULL,")
        con.executescript(
            'ALTER TABLE "update" RENAME TO old_update;'
            f"{sql};"
            'INSERT INTO "update" SELECT * FROM old_update; DROP TABLE old_update;'
        )


def test_an_older_database_is_rebuilt_to_hold_them_with_its_rows_intact(tmp_path: Path) -> None:
    db = tmp_path / "study.sqlite"
    run_study(SMALL, db)
    before = _rows(db, "update")
    _as_written_before(db)
    assert _not_null(db) >= set(NULLABLE_UPDATE_COLUMNS)
    assert _rows(db, "update") == before
    StudyStore(db).close()  # opened to write: brought to today's table
    assert not _not_null(db) & set(NULLABLE_UPDATE_COLUMNS)
    assert _rows(db, "update") == before
    # A study begun in such a database, whose updates are rejected, now finishes in it (its
    # first episode failed on NOT NULL before).
    other = tmp_path / "diverging.sqlite"
    prepare_study(DIVERGING, other)[0].close()
    _as_written_before(other)
    with pytest.warns(UpdateRejectedWarning):
        run_study(DIVERGING, other)
    assert len(_rows(other, "update")) == 3


def test_an_upgrade_killed_half_way_leaves_the_table_as_it_was(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Python's sqlite3 committed each ALTER TABLE on its own: a process stopped after the
    rename left every update row in a table aside, and the rerun made an empty one."""
    from shared_autonomy.store import schema, upgrade

    db = tmp_path / "study.sqlite"
    run_study(SMALL, db)
    _as_written_before(db)
    before = _rows(db, "update")

    def stopped(*args: object, **kwargs: object) -> None:
        raise KeyboardInterrupt  # as Ctrl-C (or a kill) right after the rename

    monkeypatch.setattr(schema.Base.metadata, "create_all", stopped)
    with pytest.raises(KeyboardInterrupt):
        upgrade.allow_rejected_updates(StudyStore(db, create=False).engine)
    monkeypatch.undo()
    with closing(sqlite3.connect(db)) as con:
        tables = {name for (name,) in con.execute("SELECT name FROM sqlite_master")}
    assert "update_before_nullable_losses" not in tables
    assert _rows(db, "update") == before and _not_null(db) >= set(NULLABLE_UPDATE_COLUMNS)
    StudyStore(db).close()  # the next open finishes the upgrade
    assert _rows(db, "update") == before and not _not_null(db) & set(NULLABLE_UPDATE_COLUMNS)


def test_added_metric_columns_are_filled_in_the_transaction_that_adds_them(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The columns were committed before the statement that fills them: stopped between the
    two, the next open found nothing missing and never computed them."""
    from shared_autonomy.store import upgrade

    db = tmp_path / "study.sqlite"
    run_study(SMALL, db)
    with closing(sqlite3.connect(db)) as con:  # as a database written before `n_shown`
        columns = [row[1] for row in con.execute("PRAGMA table_info(episode)")]
        for name in upgrade.ADDED_EPISODE_COLUMNS:
            if name in columns:
                con.execute(f"ALTER TABLE episode DROP COLUMN {name}")
        con.commit()

    def stopped(*args: object, **kwargs: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(upgrade, "update", stopped)
    with pytest.raises(KeyboardInterrupt):
        upgrade.add_rates_per_shown(StudyStore(db, create=False).engine)
    monkeypatch.undo()
    with closing(sqlite3.connect(db)) as con:
        columns = [row[1] for row in con.execute("PRAGMA table_info(episode)")]
    assert not set(upgrade.ADDED_EPISODE_COLUMNS) & set(columns)  # nothing half-done


def test_a_refused_study_leaves_an_older_database_as_it_was(tmp_path: Path) -> None:
    """Opening the database to write upgraded it first: a command refused for another seed had
    already rebuilt the older tables, which the earlier version could then not read."""
    from shared_autonomy.errors import ConfigError

    db = tmp_path / "study.sqlite"
    run_study(SMALL, db)
    _as_written_before(db)
    with closing(sqlite3.connect(db)) as con:
        schema_before = con.execute("SELECT sql FROM sqlite_master ORDER BY name").fetchall()
    with pytest.raises(ConfigError, match=r"with seed = 0, not 7"):
        run_study(SMALL.with_overrides(seed=7), db)
    with closing(sqlite3.connect(db)) as con:
        assert (
            con.execute("SELECT sql FROM sqlite_master ORDER BY name").fetchall() == schema_before
        )
    assert _not_null(db) >= set(NULLABLE_UPDATE_COLUMNS)
    run_study(SMALL, db)  # the same settings open it, upgrade it and find it done
    assert not _not_null(db) & set(NULLABLE_UPDATE_COLUMNS)
