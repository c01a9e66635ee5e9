"""One console per participant: a second console serving the same person on the same database
is refused (it would delete the first one's episode and interleave their steps)."""

from __future__ import annotations

import signal
import subprocess
import sys
import textwrap
import uuid
from collections.abc import Callable
from pathlib import Path

import pytest
from console_kit import api_state

from shared_autonomy.cli import main
from shared_autonomy.console import Console
from shared_autonomy.console.lease import hold, lock_file
from shared_autonomy.errors import ConfigError

BUSY = r"participant 'H01' is being served by another console on this database"


def test_a_second_console_for_the_same_person_is_refused(
    make_console: Callable[..., Console], tmp_path: Path
) -> None:
    db = tmp_path / "lab" / "study.sqlite"
    first = make_console("EXP-5", db=db)
    with pytest.raises(ConfigError, match=BUSY + r" \(pid \d+; lock '.*study\.serving-"):
        make_console("EXP-5", db=db)
    beside = make_console("EXP-5", db=db, participant="H02")  # another person, same database
    assert api_state(beside)["participant"] == "H02"
    assert api_state(first)["participant"] == "H01"  # the first is still serving
    first.stop()
    again = make_console("EXP-5", db=db)  # stopped, it let go
    assert api_state(again)["participant"] == "H01"


def test_serve_exits_2_while_another_console_serves_the_person(
    policy_file: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from test_serve_cli import write_study

    study = write_study(tmp_path / "study.toml", policy_file)
    db = tmp_path / "study.sqlite"
    lease = hold(db, "H01")
    try:
        command = ["serve", "--study", str(study), "--participant", "H01", "--port", "0"]
        assert main([*command, "--db", str(db)]) == 2
        assert "being served by another console" in capsys.readouterr().err
    finally:
        lease.release()


def test_a_console_killed_outright_leaves_no_lease(tmp_path: Path) -> None:
    db = tmp_path / "study.sqlite"
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            textwrap.dedent(
                f"""
                import sys, time
                from shared_autonomy.console.lease import hold
                lease = hold({str(db)!r}, "H01")
                print("held", flush=True)
                time.sleep(600)
                """
            ),
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "held"
        with pytest.raises(ConfigError, match=rf"{BUSY} \(pid {holder.pid};"):
            hold(db, "H01")
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait(30)
    hold(db, "H01").release()  # the kernel let go with the process
    assert lock_file(db, "H01").parent == db.parent


def test_a_postgresql_lease_is_one_per_person(postgres_url: str) -> None:
    import psycopg

    name = f"lease_{uuid.uuid4().hex[:8]}"
    with psycopg.connect(postgres_url, autocommit=True) as c:
        c.execute(f"CREATE DATABASE {name}")
    url = postgres_url.rsplit("/", 1)[0] + f"/{name}"
    first = hold(url, "H01")
    with pytest.raises(ConfigError, match=BUSY + r" \(a session advisory lock"):
        hold(url, "H01")
    hold(url, "H02").release()
    first.release()
    first.release()  # idempotent
    hold(url, "H01").release()


def test_a_sqlite_url_with_a_driver_is_the_same_file(tmp_path: Path) -> None:
    """``sqlite+pysqlite:///…`` was taken for a PostgreSQL URL (pg_try_advisory_lock failed on
    SQLite, after the study and participant rows were written)."""
    db = tmp_path / "study.sqlite"
    first = hold(f"sqlite+pysqlite:///{db}", "H01")
    try:
        with pytest.raises(ConfigError, match=BUSY):
            hold(db, "H01")
    finally:
        first.release()
    assert lock_file(f"sqlite+pysqlite:///{db}?timeout=5", "H01") == lock_file(db, "H01")
