"""Leases on a study database: one holder at a time of something only one process may do.

Two processes doing the same writer's work on one database destroy each other's: two
``study`` commands both create the study's runs and play every run twice (or the second dies
with an ``IntegrityError``); two consoles serving one person delete and interleave each
other's episodes (:mod:`shared_autonomy.console.lease`). A lease names what it guards and is
refused while another process holds it:

- a SQLite database: an exclusive ``flock`` on a lock file beside the database file (the lock
  is the kernel's, so a holder killed with ``kill -9`` leaves none behind; the file holds the
  holder's pid, for the message). :func:`hold_file` with ``remove=True`` deletes the file when
  the lease ends;
- PostgreSQL: a session advisory lock (``pg_try_advisory_lock``) on a connection the lease
  keeps open, which the server drops with the connection.

The study runner's lease (:func:`hold_study`) is on the whole database:

>>> import tempfile, pathlib
>>> db = pathlib.Path(tempfile.mkdtemp()) / "study.sqlite"
>>> first = hold_study(db)
>>> try:
...     hold_study(db)
... except ConfigError as error:
...     print(str(error).split(" (")[0])
another `shared-autonomy study` is running on this database
>>> first.release(); sorted(p.name for p in db.parent.iterdir())  # its lock file removed
[]
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

from sqlalchemy.engine import URL, make_url
from sqlalchemy.exc import ArgumentError

from shared_autonomy.errors import ConfigError

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows: no flock, the lease is not enforced there
    fcntl = None  # type: ignore[assignment]

Busy = Callable[[str], ConfigError]
"""The refusal while another holds the lease, given who holds it (``pid 123; lock '…'``)."""


class Lease:
    """Held until :meth:`release` (idempotent)."""

    def __init__(self, release: Callable[[], None] | None = None) -> None:
        self._release = release

    def release(self) -> None:
        release, self._release = self._release, None
        if release is not None:
            release()


def on_server(db: str | Path) -> bool:
    """Whether ``db`` (a path or URL) is a database server's (PostgreSQL), not a SQLite file
    (a path, or a ``sqlite:///`` or ``sqlite+pysqlite:///`` URL).

    >>> on_server("runs/study.sqlite"), on_server("sqlite+pysqlite:///s.sqlite")
    (False, False)
    >>> on_server("postgresql://study@host/study")
    True
    """
    text = str(db)
    return "://" in text and not _url(text).drivername.startswith("sqlite")


def sqlite_path(db: str | Path) -> Path:
    """The file of a SQLite database given as a path or a ``sqlite[+driver]:///`` URL (as
    SQLAlchemy reads it: percent-escapes decoded, the query dropped; a SQLite URI's
    ``file:`` prefix and query too).

    >>> str(sqlite_path("sqlite+pysqlite:////data/study.sqlite?timeout=5"))
    '/data/study.sqlite'
    >>> str(sqlite_path("sqlite:///file:runs/s.sqlite?mode=ro&uri=true"))
    'runs/s.sqlite'
    """
    text = str(db)
    if "://" in text:
        database = _url(text).database or ""
        text = database.removeprefix("file:").split("?", 1)[0]
    return Path(text).expanduser()


def _url(text: str) -> URL:
    try:
        return make_url(text)
    except ArgumentError:
        raise ConfigError(
            f"study database {text!r} is neither a file path nor a database URL "
            "(sqlite:///study.sqlite, postgresql://user@host/db)"
        ) from None


def hold_file(path: Path, busy: Busy, what: str, remove: bool = False) -> Lease:
    """An exclusive ``flock`` on ``path`` (created, with its folder); ``remove``: the file is
    deleted when the lease ends. ``what`` names the lock in other errors."""
    if fcntl is None:  # pragma: no cover
        return Lease()
    while True:
        descriptor = _open(path, what)
        try:
            fcntl.flock(descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(descriptor, 64, 0).decode("utf-8", "replace").strip()
            os.close(descriptor)
            raise busy(f"pid {holder or '?'}; lock {str(path)!r}") from None
        except OSError as error:
            os.close(descriptor)
            raise ConfigError(f"cannot lock {what} {str(path)!r} ({error})") from None
        if not remove or _still_there(descriptor, path):
            break
        # The holder before removed the file between our open and our lock: lock the new one.
        os.close(descriptor)
    os.ftruncate(descriptor, 0)
    os.pwrite(descriptor, f"{os.getpid()}\n".encode(), 0)

    def release() -> None:
        if remove:  # unlinked while locked: a process waiting on it then sees it gone
            Path(path).unlink(missing_ok=True)
        os.close(descriptor)

    return Lease(release)


def _open(path: Path, what: str) -> int:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        return os.open(path, os.O_RDWR | os.O_CREAT, 0o600)
    except OSError as error:
        raise ConfigError(f"cannot open {what} {str(path)!r} ({error})") from None


def _still_there(descriptor: int, path: Path) -> bool:
    """Whether ``path`` is still the file open as ``descriptor``."""
    try:
        now = os.stat(path)
    except FileNotFoundError:
        return False
    held = os.fstat(descriptor)
    return (now.st_dev, now.st_ino) == (held.st_dev, held.st_ino)


def hold_advisory(url: str, name: str, busy: Busy, what: str) -> Lease:
    """A PostgreSQL session advisory lock on the key ``name`` hashes to, on a connection kept
    open until the lease ends."""
    from sqlalchemy import create_engine, text
    from sqlalchemy.pool import NullPool

    from shared_autonomy.store.url import database_url, shown_url

    digest = hashlib.sha256(name.encode()).digest()
    key = int.from_bytes(digest[:8], "big", signed=True)  # PostgreSQL's bigint
    engine = create_engine(database_url(url), poolclass=NullPool)
    connection: Any = None
    try:
        connection = engine.connect()
        got = connection.execute(text("SELECT pg_try_advisory_lock(:key)"), {"key": key}).scalar()
        connection.commit()
    except Exception as error:
        if connection is not None:
            connection.close()
        engine.dispose()
        raise ConfigError(f"cannot take {what} on {shown_url(url)} ({error})") from None
    if not got:
        connection.close()
        engine.dispose()
        raise busy("a session advisory lock on the server")

    def release() -> None:
        connection.close()
        engine.dispose()

    return Lease(release)


def _study_busy(holder: str) -> ConfigError:
    return ConfigError(
        f"another `shared-autonomy study` is running on this database ({holder}): wait for it "
        "to finish, or stop it (Ctrl-C in its terminal) and rerun this command to resume the "
        "study; two at once would run every run twice"
    )


def study_lock_file(db: str | Path) -> Path:
    """The study runner's lock file beside a SQLite database file (there while it runs):
    beside the file itself, symbolic links followed, so that every path to one database takes
    one lock (a hard link is another name the lock cannot see)."""
    path = sqlite_path(db).resolve()
    return path.with_name(f"{path.name}.lock")


def hold_study(db: str | Path) -> Lease:
    """The study runner's lease on the database ``db`` (a path or URL): one ``study`` command
    at a time. Its lock file is removed when it ends (one a killed runner left is taken over).

    Raises:
        ConfigError: another ``study`` holds it (names its process), or the lock cannot be
            taken (names the file or the server's error).
    """
    what = "the study runner's lock"
    if on_server(db):
        return hold_advisory(str(db), "shared-autonomy study", _study_busy, what)
    return hold_file(study_lock_file(db), _study_busy, what, remove=True)
