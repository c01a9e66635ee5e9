"""What ``--db`` may be: a path or a URL, read or written, and what each refuses."""

from __future__ import annotations

import sqlite3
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
