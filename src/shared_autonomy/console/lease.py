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

The mechanics are :mod:`shared_autonomy.store.lease`'s, which also keeps one ``study`` command
at a time on a database.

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
from collections.abc import Callable
from pathlib import Path

from shared_autonomy.errors import ConfigError
from shared_autonomy.store.lease import Lease, hold_advisory, hold_file, on_server, sqlite_path

ParticipantLease = Lease
"""Held while a console serves one participant; ``release()`` ends it (idempotent)."""


def _busy(participant: str) -> Callable[[str], ConfigError]:
    def busy(holder: str) -> ConfigError:
        return ConfigError(
            f"participant {participant!r} is being served by another console on this database "
            f"({holder}): stop that console first (Ctrl-C in its terminal), or serve another "
            "participant; two consoles would delete and interleave each other's episodes"
        )

    return busy


def _digest(participant: str) -> str:
    return hashlib.sha256(participant.encode("utf-8")).hexdigest()[:16]


def lock_file(db: str | Path, participant: str) -> Path:
    """The lock file of ``participant`` beside a SQLite database file (symbolic links
    followed: one lock for every path to the file)."""
    path = sqlite_path(db).resolve()
    return path.with_name(f"{path.stem}.serving-{_digest(participant)}.lock")


def hold(db: str | Path, participant: str) -> ParticipantLease:
    """The lease on ``participant`` of the study in ``db`` (a path or URL).

    Raises:
        ConfigError: another console holds it (names its process), or the lock cannot be
            taken (names the file or the server's error).
    """
    busy, what = _busy(participant), "the console's lease"
    if on_server(db):
        return hold_advisory(str(db), f"shared-autonomy serve {participant}", busy, what)
    return hold_file(lock_file(db, participant), busy, what)
