"""What ``--db`` may be: a path or a URL, read or written, and what each refuses."""

from __future__ import annotations

import sqlite3
from collections.abc import Callable
from contextlib import closing
from pathlib import Path

import pytest

from shared_autonomy.errors import ConfigError
from shared_autonomy.store.url import database_url


def test_a_sqlite_url_of_a_missing_file_is_refused_to_read_and_not_made(tmp_path: Path) -> None:
    """A read-only command given ``sqlite:///missing.sqlite`` created it, empty."""
    missing = tmp_path / "missing.sqlite"
    with pytest.raises(ConfigError, match="does not exist"):
        database_url(f"sqlite:///{missing}", create=False)
    assert not missing.exists()
    with pytest.raises(ConfigError, match="is a folder"):
        database_url(f"sqlite:///{tmp_path}", create=False)


def test_a_sqlite_uri_is_left_to_sqlite(tmp_path: Path) -> None:
    """SQLAlchemy's documented read-only form (``file:…?mode=ro&uri=true``) names no path the
    checks could test; it was refused as a missing file."""
    db = tmp_path / "s.sqlite"
    with closing(sqlite3.connect(db)) as connection:
        connection.execute("CREATE TABLE t (x)")
    url = database_url(f"sqlite:///file:{db}?mode=ro&uri=true", create=False)
    assert url.query["mode"] == "ro" and url.database == f"file:{db}"


@pytest.mark.parametrize(
    ("url", "fix"),
    [
        ("postgresql+psycopg2://u@h/db", r"the driver 'psycopg2' is not the one .* postgresql://"),
        ("postgresql+asyncpg://u@h/db", r"the driver 'asyncpg' is not the one"),
        ("sqlite+aiosqlite:///s.sqlite", r"the driver 'aiosqlite' is not the one .* sqlite://"),
        ("mysql://u@h/db", r"'mysql' is not supported; use a SQLite path or a postgresql://"),
    ],
)
def test_a_driver_shared_autonomy_does_not_install_is_named_with_the_url_to_write(
    url: str, fix: str
) -> None:
    """``postgresql+psycopg2://`` was accepted, then failed with ModuleNotFoundError (and a
    read-only command read ``sqlite+aiosqlite://`` with SQLite's own module, unasked)."""
    for create in (True, False):
        with pytest.raises(ConfigError, match=fix):
            database_url(url, create=create)


def _new_database(server: str) -> str:
    import uuid

    import psycopg

    name = f"study_{uuid.uuid4().hex[:8]}"
    with psycopg.connect(server, autocommit=True) as connection:
        connection.execute(f"CREATE DATABASE {name}")
    return server.rsplit("/", 1)[0] + f"/{name}"


def test_postgresql_holds_every_seed_and_name_a_study_may_have(
    postgres_url: str, tmp_path: Path
) -> None:
    """A seed above 2**31 - 1 (its column was PostgreSQL's INTEGER) or a name over 200
    characters was a DataError traceback, after the tables were made."""
    from shared_autonomy.env import WorldTables, get_encoder, load_layout
    from shared_autonomy.policy import Policy
    from shared_autonomy.store import StudyStore
    from shared_autonomy.study import StudyConfig, run_study

    tables = WorldTables.of(load_layout("paper"))
    policy = str(Policy(get_encoder("paper").size(tables), seed=7).save(tmp_path / "pi0.pt"))
    url = _new_database(postgres_url)
    config = StudyConfig(
        name="n" * 250, seed=2**63 - 1, participants=2, episodes=1,
        experiments=("EXP-1", "EXP-5"), policy=policy,
    )  # fmt: skip
    run_study(config, url)
    assert StudyStore(url, create=False).counts()["episode"] == 4


def test_an_earlier_versions_narrow_study_columns_are_widened_in_place(
    postgres_url: str, tmp_path: Path
) -> None:
    """``create_all`` changes no existing column: a database an earlier version made kept
    INTEGER and VARCHAR, and a large seed still failed there."""
    import psycopg

    from shared_autonomy.env import WorldTables, get_encoder, load_layout
    from shared_autonomy.policy import Policy
    from shared_autonomy.store import StudyStore
    from shared_autonomy.study import StudyConfig, run_study

    url = _new_database(postgres_url)
    StudyStore(url).close()
    with psycopg.connect(url, autocommit=True) as connection:  # as an earlier version made it
        connection.execute(
            "ALTER TABLE study ALTER COLUMN seed TYPE INTEGER, ALTER COLUMN name TYPE "
            "VARCHAR(200), ALTER COLUMN policy TYPE VARCHAR(500)"
        )
    tables = WorldTables.of(load_layout("paper"))
    policy = str(Policy(get_encoder("paper").size(tables), seed=7).save(tmp_path / "pi0.pt"))
    config = StudyConfig(
        seed=2**40, participants=2, episodes=1, experiments=("EXP-1", "EXP-5"), policy=policy
    )
    run_study(config, url)
    with psycopg.connect(url) as connection:
        types = dict(
            connection.execute(
                "SELECT column_name, data_type FROM information_schema.columns "
                "WHERE table_name = 'study' AND column_name IN ('seed', 'name', 'policy')"
            ).fetchall()
        )
    assert types == {"seed": "bigint", "name": "text", "policy": "text"}


def test_a_postgresql_role_that_may_not_create_tables_is_told_so(postgres_url: str) -> None:
    """PostgreSQL 15 grants CREATE on ``public`` to the database's owner only: the refusal
    read "not a study database … give the file `study` wrote"."""
    import psycopg

    from shared_autonomy.store import StudyStore

    url = _new_database(postgres_url)
    with psycopg.connect(url, autocommit=True) as connection:
        connection.execute("DROP ROLE IF EXISTS reader")
        connection.execute("CREATE ROLE reader LOGIN")
        connection.execute("REVOKE CREATE ON SCHEMA public FROM PUBLIC")
    reader = url.replace("postgresql://study@", "postgresql://reader@", 1)
    with pytest.raises(ConfigError, match=r"may not create the study's tables .* GRANT CREATE"):
        StudyStore(reader)


@pytest.fixture
def read_only_folder(tmp_path: Path, make_unwritable: Callable[[Path], None]) -> Path:
    """A folder holding a finished study's database (closed cleanly: no ``-wal``, no
    ``-shm``), which its user cannot write."""
    from shared_autonomy.cli import main

    folder = tmp_path / "archive"
    argv = ["study", "--participants", "2", "--episodes", "2", "--experiments", "1,5"]
    assert main([*argv, "--db", str(folder / "study.sqlite"), "--quiet", "--no-analysis"]) == 0
    assert sorted(p.name for p in folder.iterdir()) == ["study.sqlite"]
    make_unwritable(folder)
    return folder


def test_a_finished_study_in_a_read_only_folder_is_exported_and_analysed(
    read_only_folder: Path, tmp_path: Path
) -> None:
    """Its readers need to create ``-shm`` beside a WAL database: export and analyze failed
    with "unable to open database file", though `study` refused the folder saying that they
    read it as it is."""
    from shared_autonomy.cli import main

    db = str(read_only_folder / "study.sqlite")
    before = (read_only_folder / "study.sqlite").read_bytes()
    assert main(["export", db, "--out", str(tmp_path / "export")]) == 0
    assert main(["analyze", db, "--out", str(tmp_path / "report"), "--lh-steps", "1"]) == 0
    assert (tmp_path / "export" / "episodes.csv").is_file()
    # Through a link in a folder it can write: the file's own folder is what counts.
    link = tmp_path / "link.sqlite"
    link.symlink_to(read_only_folder / "study.sqlite")
    assert main(["export", str(link), "--out", str(tmp_path / "export2")]) == 0
    assert (read_only_folder / "study.sqlite").read_bytes() == before
    assert sorted(p.name for p in read_only_folder.iterdir()) == ["study.sqlite"]


def test_uncheckpointed_commits_in_a_read_only_folder_are_named_not_skipped(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Opened immutable, SQLite would ignore the ``-wal`` file, and its commits with it."""
    from shared_autonomy.store import url as urls

    db = tmp_path / "study.sqlite"
    db.write_bytes(b"x")
    (tmp_path / "study.sqlite-wal").write_bytes(b"commits")
    monkeypatch.setattr(urls.os, "access", lambda path, mode: False)  # a read-only folder
    with pytest.raises(ConfigError, match=r"has a -wal file of commits .* copy the database"):
        urls._reading(str(db), db)
    (tmp_path / "study.sqlite-shm").write_bytes(b"index")  # the writer's index: read with it
    assert urls._reading(str(db), db).query == {"mode": "ro", "uri": "true"}
