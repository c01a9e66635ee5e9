"""Where a study database lives: a SQLite path, or a PostgreSQL URL (psycopg 3).

>>> database_url("study.sqlite").drivername, database_url("postgresql://u@h/db").drivername
('sqlite', 'postgresql+psycopg')
"""

from __future__ import annotations

import os
import re
import sqlite3
from contextlib import closing
from pathlib import Path
from typing import Any

from sqlalchemy.engine import URL, make_url
from sqlalchemy.exc import ArgumentError

from shared_autonomy.errors import ConfigError
from shared_autonomy.store.schema import Base


def _writable(text: str, path: Path) -> None:
    """Refuse a database file, or a folder, that cannot be written: a study writes to the file
    and beside it (SQLite's ``-wal`` and ``-shm``), and found out only at its first write."""
    for place, what in ((path, "file"), (path.parent, "folder")):
        if place.exists() and not os.access(place, os.W_OK):
            raise ConfigError(
                f"--db {text!r}: the {what} {str(place)!r} is read-only: make it writable, or "
                "copy the database to a folder you can write (analyze and export read it as "
                "it is)"
            )


def _not_foreign(text: str, path: Path) -> None:
    """Refuse a SQLite file that holds tables, none of them a study's: some other program's
    database, which the study's tables would be added to (and its journal switched to WAL).
    Looked at read-only, before anything connects to it."""
    if not path.is_file() or path.stat().st_size == 0:
        return
    try:
        with closing(sqlite3.connect(f"{path.resolve().as_uri()}?mode=ro", uri=True)) as con:
            rows = con.execute("SELECT name FROM sqlite_master WHERE type = 'table'").fetchall()
    except sqlite3.DatabaseError:
        return  # not a database at all: opening it says so
    tables = {name for (name,) in rows}
    if tables and not tables & set(Base.metadata.tables):
        raise ConfigError(
            f"--db {text!r} is a SQLite database of something else (its tables: "
            f"{', '.join(sorted(tables)[:5])}): give a new file, or a study's database"
        )


def absolute_url(target: str | Path) -> str:
    """``target`` as a worker in another folder reads it: a SQLite path made absolute (``~``
    expanded), a URL as it is.

    >>> absolute_url("postgresql://host/study")
    'postgresql://host/study'
    >>> absolute_url("/runs/study.sqlite")
    '/runs/study.sqlite'
    """
    text = str(target)
    return text if "://" in text else str(Path(text).expanduser().resolve())


def shown_url(target: str | Path) -> str:
    """``target`` as it may be printed: a URL's password masked, a path as it is.

    >>> shown_url("postgresql://study:secret@db/study")
    'postgresql://study:***@db/study'
    """
    text = str(target)
    if "://" not in text:
        return text
    try:
        return make_url(text).render_as_string(hide_password=True)
    except ArgumentError:
        return text


def _check_sqlite_file(text: str, path: Path, create: bool) -> None:
    """Refuse a SQLite file the command cannot use: a folder; to read (``create=False``), a
    missing or empty file; to write, an unwritable or foreign one (its folder is made)."""
    if path.is_dir():
        raise ConfigError(
            f"study database {text!r} is a folder: give the database file in it, e.g. "
            f"{str(path / 'study.sqlite')!r}"
        )
    if not create and not path.is_file():
        raise ConfigError(
            f"study database {text!r} does not exist: give the path of a database that "
            "`shared-autonomy study` wrote (or a database URL)"
        )
    if not create and path.stat().st_size == 0:  # SQLite would make it a database
        raise ConfigError(
            f"study database {text!r} is empty (0 bytes): give the path of a database "
            "that `shared-autonomy study` wrote"
        )
    if not create:
        return
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise ConfigError(
            f"--db {text!r}: cannot create the folder {str(path.parent)!r} ({error})"
        ) from None
    _writable(text, path)
    _not_foreign(text, path)


def _reading(text: str, path: Path) -> URL:
    """The URL that reads the SQLite file ``path`` as it is. A study's database is in WAL
    mode, whose readers create ``-shm`` (and ``-wal``) beside it: in a folder they cannot
    write (a read-only mount, an archive) a plain open fails, so there it is opened read-only,
    ``immutable`` when no ``-wal`` holds commits beyond the file (a clean close), else with
    the ``-shm`` the writer left."""
    real = path.resolve()  # the folder and siblings of the file itself, links followed
    folder = real.parent
    if os.access(folder, os.W_OK):
        return URL.create("sqlite", database=str(path))
    path = real
    wal, shm = (path.with_name(path.name + suffix) for suffix in ("-wal", "-shm"))
    if wal.is_file() and wal.stat().st_size > 0:
        if not shm.is_file():
            raise ConfigError(
                f"study database {text!r} has a -wal file of commits not yet in the database "
                f"file, and its folder {str(folder)!r} is read-only, so SQLite cannot read them: "
                "copy the database and its -wal file together into a folder you can write, "
                "and give that copy"
            )
        query = {"mode": "ro", "uri": "true"}
    else:
        query = {"immutable": "1", "uri": "true"}
    return URL.create("sqlite", database=path.as_uri(), query=query)


def database_url(target: str | Path, create: bool = True) -> URL:
    """A SQLAlchemy URL from a path (SQLite) or a URL; ``postgresql://`` uses psycopg 3.

    With ``create=False`` a SQLite path must name an existing file (reading never makes one).
    """
    text = str(target)
    if "://" not in text and re.match(r"[A-Za-z][A-Za-z0-9+.-]+:/", text):
        raise ConfigError(
            f"study database {text!r} looks like a URL with one slash after its scheme: write "
            "postgresql://user@host/db (or give a file path without a scheme)"
        )
    if "://" not in text:
        path = Path(text).expanduser()
        _check_sqlite_file(text, path, create)
        return URL.create("sqlite", database=str(path)) if create else _reading(text, path)
    try:
        url = make_url(text)
    except ArgumentError:
        raise ConfigError(
            f"study database {text!r} is neither a file path nor a database URL "
            "(sqlite:///study.sqlite, postgresql://user@host/db)"
        ) from None
    if url.drivername.startswith("sqlite") and url.database in (None, "", ":memory:"):
        raise ConfigError(
            f"study database {text!r} is an in-memory database, which keeps nothing once the "
            "command ends: give a file path (study.sqlite) or sqlite:///study.sqlite"
        )
    if url.drivername in {"postgresql", "postgres"}:
        url = url.set(drivername="postgresql+psycopg")
    if url.drivername not in {"sqlite", "sqlite+pysqlite", "postgresql+psycopg"}:
        driver = url.drivername.partition("+")[2]
        if url.drivername.startswith(("sqlite", "postgres")) and driver:
            raise ConfigError(
                f"study database {text!r}: the driver {driver!r} is not the one shared-autonomy "
                f"installs: write {url.drivername.partition('+')[0]}:// (SQLite's own module, "
                "or psycopg 3 for PostgreSQL)"
            )
        raise ConfigError(
            f"study database {text!r}: {url.drivername!r} is not supported; use a SQLite path "
            "or a postgresql:// URL"
        )
    uri = str(url.query.get("uri", "")).lower() in ("true", "1") or str(url.database).startswith(
        "file:"
    )
    if url.drivername.startswith("sqlite") and url.database is not None and not uri:
        # The checks of a path (a read-only command given a URL of a missing file made it); a
        # SQLite URI (``file:…?mode=ro&uri=true``) is SQLite's to open as it says.
        _check_sqlite_file(text, Path(url.database).expanduser(), create)
        if not create and not url.query:
            return _reading(text, Path(url.database).expanduser())
    return url


def sqlite_pragmas(dbapi_connection: Any, _record: Any) -> None:
    """A writer's connection: WAL (readers beside one writer), and its durability."""
    cursor = dbapi_connection.cursor()
    cursor.execute("PRAGMA journal_mode=WAL")
    # NORMAL in WAL mode: a commit survives the process being killed (not a power cut).
    cursor.execute("PRAGMA synchronous=NORMAL")
    cursor.close()
    sqlite_read_pragmas(dbapi_connection, _record)


def sqlite_read_pragmas(dbapi_connection: Any, _record: Any) -> None:
    """A reader's connection: the file's journal mode is left as it is (switching it to WAL
    rewrote a database that was only exported or analysed)."""
    cursor = dbapi_connection.cursor()
    cursor.execute("PRAGMA foreign_keys=ON")
    cursor.execute("PRAGMA busy_timeout=60000")
    cursor.close()
