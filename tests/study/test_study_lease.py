"""One `study` command at a time on a database: a second one, started while the first runs,
is refused and changes nothing (two used to create every run twice, or the second died with
an IntegrityError traceback)."""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import time
from contextlib import closing
from pathlib import Path

import pytest

from shared_autonomy.cli import main
from shared_autonomy.env import WorldTables, get_encoder, load_layout
from shared_autonomy.errors import ConfigError
from shared_autonomy.policy import Policy
from shared_autonomy.store.lease import hold_study, study_lock_file
from shared_autonomy.study import StudyConfig, run_study

BUSY = r"another `shared-autonomy study` is running on this database"


@pytest.fixture(scope="module")
def policy_path(tmp_path_factory: pytest.TempPathFactory) -> str:
    tables = WorldTables.of(load_layout("paper"))
    policy = Policy(get_encoder("paper").size(tables), seed=7)
    return str(policy.save(tmp_path_factory.mktemp("policy") / "pi0.pt"))


def _command(policy_path: str, db: Path, episodes: int = 3) -> list[str]:
    return [
        "study", "--participants", "2", "--episodes", str(episodes), "--experiments", "1,5",
        "--policy", policy_path, "--db", str(db), "--out", str(db.parent), "--no-analysis",
        "--quiet",
    ]  # fmt: skip


def _episodes(db: Path) -> int:
    """Complete episodes stored so far (0 before the schema is there)."""
    try:
        return int(_table(db, "SELECT count(*) FROM episode WHERE status = 'complete'")[0][0])
    except sqlite3.OperationalError:
        return 0


def _table(db: Path, query: str) -> list[tuple[object, ...]]:
    with closing(sqlite3.connect(f"file:{db}?mode=ro", uri=True)) as connection:
        return connection.execute(query).fetchall()


def test_a_second_study_while_one_runs_is_refused_and_the_first_finishes(
    policy_path: str, tmp_path: Path
) -> None:
    db = tmp_path / "study.sqlite"
    first = subprocess.Popen(
        [sys.executable, "-m", "shared_autonomy", *_command(policy_path, db, episodes=6)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 120
        while not _episodes(db):
            assert first.poll() is None and time.monotonic() < deadline, "the first never began"
            time.sleep(0.01)
        os.kill(first.pid, signal.SIGSTOP)  # paused with its lease, however fast the machine
        try:
            second = subprocess.run(
                [sys.executable, "-m", "shared_autonomy", *_command(policy_path, db, episodes=6)],
                capture_output=True,
                text=True,
                timeout=120,
            )
        finally:
            os.kill(first.pid, signal.SIGCONT)
        assert second.returncode == 2, second.stdout + second.stderr
        assert BUSY in second.stderr and f"(pid {first.pid};" in second.stderr
        assert "Traceback" not in second.stderr
        assert first.wait(timeout=300) == 0, first.stderr.read() if first.stderr else ""
    finally:
        if first.poll() is None:
            first.kill()
            first.wait()
    # One study, each run once, every episode once; the lock file gone with its runner.
    assert _table(db, "SELECT count(*) FROM study") == [(1,)]
    assert _table(db, "SELECT count(*), count(DISTINCT participant_id || experiment) FROM run") == [
        (4, 4)
    ]
    assert _table(db, "SELECT count(*) FROM episode WHERE status = 'complete'") == [(24,)]
    assert not study_lock_file(db).exists()


def test_refused_while_held_creates_nothing(
    policy_path: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    db = tmp_path / "new" / "study.sqlite"
    lease = hold_study(db)
    try:
        before = sorted(p.name for p in db.parent.iterdir())
        assert main(_command(policy_path, db)) == 2
        assert BUSY in capsys.readouterr().err
        assert sorted(p.name for p in db.parent.iterdir()) == before  # no database made
    finally:
        lease.release()
    assert not db.parent.exists() or not any(db.parent.iterdir())


def test_a_runner_killed_outright_is_taken_over(policy_path: str, tmp_path: Path) -> None:
    """A `kill -9` leaves the lock file (not the lock): the next runner takes it, resumes the
    study and removes the file when it ends."""
    db = tmp_path / "study.sqlite"
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import time; from shared_autonomy.store.lease import hold_study; "
            f"hold_study({str(db)!r}); print('held', flush=True); time.sleep(600)",
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "held"
        with pytest.raises(ConfigError, match=rf"{BUSY} \(pid {holder.pid};"):
            hold_study(db)
    finally:
        os.kill(holder.pid, signal.SIGKILL)
        holder.wait()
    assert study_lock_file(db).exists()
    config = StudyConfig(participants=2, episodes=2, experiments=("EXP-1",), policy=policy_path)
    assert len(run_study(config, db).runs) == 2
    assert not study_lock_file(db).exists()


def test_postgres_holds_one_runner(postgres_url: str) -> None:
    first = hold_study(postgres_url)
    try:
        with pytest.raises(ConfigError, match=rf"{BUSY} \(a session advisory lock"):
            hold_study(postgres_url)
    finally:
        first.release()
    hold_study(postgres_url).release()  # released, it can be taken again


def test_the_lease_is_held_with_workers_too(policy_path: str, tmp_path: Path) -> None:
    """`--workers N` closed the store before forking, and closing released the lease: a second
    study was then let in for the whole run."""
    db = tmp_path / "study.sqlite"
    seen: list[object] = []

    def progress(store: object, specs: object, done: object) -> None:
        seen.append(study_lock_file(db).exists())
        try:
            hold_study(db).release()
            seen.append("granted")
        except ConfigError:
            seen.append("refused")

    config = StudyConfig(participants=2, episodes=2, experiments=("EXP-1",), policy=policy_path)
    run_study(config, db, workers=2, progress=progress)  # type: ignore[arg-type]
    assert seen == [True, "refused"]
    assert not study_lock_file(db).exists()


def test_every_spelling_of_one_database_takes_one_lock(tmp_path: Path) -> None:
    """The lock file sits beside the file the URL names as SQLAlchemy reads it (percent-escapes
    decoded, a SQLite URI's ``file:`` prefix and query dropped: a hand-made parser kept both)
    and beside the file a symbolic link points to: two spellings took two locks."""
    target = tmp_path / "my study.sqlite"
    spellings = (
        str(target),
        f"sqlite:///{str(target).replace(' ', '%20')}",
        f"sqlite+pysqlite:///file:{target}?mode=rwc&uri=true",
    )
    link = tmp_path / "link.sqlite"
    link.symlink_to(target)
    spellings += (str(link),)  # a second runner on the link played every run twice
    assert {study_lock_file(s) for s in spellings} == {tmp_path / "my study.sqlite.lock"}
    held = hold_study(spellings[0])
    try:
        with pytest.raises(ConfigError, match=BUSY):
            hold_study(spellings[1])
    finally:
        held.release()
