"""One console per participant: the lease a console holds on the person it serves.

A console's start-up discards the person's half-written episode before replaying it, so a
second console serving the same person on the same database would delete the first one's
episode under it and interleave their steps. :func:`hold` takes a lease on ``(database,
participant)`` for the console's lifetime and refuses a second one, naming who holds it:

- a SQLite database: an exclusive ``flock`` on ``<name>.serving-<digest>.lock`` beside the
  file (the lock file stays; the lock is the kernel's, so a console killed with ``kill -9``
  leaves none behind);
- PostgreSQL: a session advisory lock (``pg_try_advisory_lock``) on a connection the lease
  keeps open, which the server drops with the connection.

>>> import tempfile, pathlib
>>> db = pathlib.Path(tempfile.mkdtemp()) / "study.sqlite"
>>> first = hold(db, "H01")
>>> try:
...     hold(db, "H01")
... except ConfigError as error:
...     print(str(error).split(":")[0])
participant 'H01' is being served by another console on this database (pid ...)
>>> hold(db, "H02").release()  # another person is served beside
>>> first.release(); hold(db, "H01").release()
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Any

from shared_autonomy.errors import ConfigError

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows: no flock, the lease is not enforced there
    fcntl = None  # type: ignore[assignment]


class ParticipantLease:
    """Held while a console serves one participant; :meth:`release` ends it (idempotent)."""

    def __init__(self, release: Any = None) -> None:
        self._release = release

    def release(self) -> None:
        release, self._release = self._release, None
        if release is not None:
            release()


def _busy(participant: str, holder: str) -> ConfigError:
    return ConfigError(
        f"participant {participant!r} is being served by another console on this database "
        f"({holder}): stop that console first (Ctrl-C in its terminal), or serve another "
        "participant; two consoles would delete and interleave each other's episodes"
    )


def _digest(participant: str) -> str:
    return hashlib.sha256(participant.encode("utf-8")).hexdigest()[:16]


def lock_file(db: str | Path, participant: str) -> Path:
    """The lock file of ``participant`` beside a SQLite database file."""
    path = Path(str(db).removeprefix("sqlite:///")).expanduser()
    return path.with_name(f"{path.stem}.serving-{_digest(participant)}.lock")


def hold(db: str | Path, participant: str) -> ParticipantLease:
    """The lease on ``participant`` of the study in ``db`` (a path or URL).

    Raises:
        ConfigError: another console holds it (names its process), or the lock cannot be
            taken (names the file or the server's error).
    """
    text = str(db)
    if "://" in text and not text.startswith("sqlite:///"):
        return _hold_server(text, participant)
    return _hold_file(lock_file(text, participant), participant)


def _hold_file(path: Path, participant: str) -> ParticipantLease:
    if fcntl is None:  # pragma: no cover
        return ParticipantLease()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        descriptor = os.open(path, os.O_RDWR | os.O_CREAT, 0o600)
    except OSError as error:
        raise ConfigError(f"cannot open the console's lock file {str(path)!r} ({error})") from None
    try:
        fcntl.flock(descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = os.pread(descriptor, 64, 0).decode("utf-8", "replace").strip()
        os.close(descriptor)
        raise _busy(participant, f"pid {holder or '?'}; lock {str(path)!r}") from None
    except OSError as error:
        os.close(descriptor)
        raise ConfigError(f"cannot lock the console's lock file {str(path)!r} ({error})") from None
    os.ftruncate(descriptor, 0)
    os.pwrite(descriptor, f"{os.getpid()}\n".encode(), 0)
    return ParticipantLease(lambda: os.close(descriptor))


def _hold_server(url: str, participant: str) -> ParticipantLease:
    from sqlalchemy import create_engine, text
    from sqlalchemy.pool import NullPool

    from shared_autonomy.store.url import database_url

    digest = hashlib.sha256(f"shared-autonomy serve {participant}".encode()).digest()
    key = int.from_bytes(digest[:8], "big", signed=True)  # PostgreSQL's bigint
    engine = create_engine(database_url(url), poolclass=NullPool)
    try:
        connection = engine.connect()
        got = connection.execute(text("SELECT pg_try_advisory_lock(:key)"), {"key": key}).scalar()
        connection.commit()
    except Exception as error:
        engine.dispose()
        raise ConfigError(f"cannot take the console's lease on {url!r} ({error})") from None
    if not got:
        connection.close()
        engine.dispose()
        raise _busy(participant, "a session advisory lock on the server")

    def release() -> None:
        connection.close()
        engine.dispose()

    return ParticipantLease(release)
