"""Bad command-line input: exit code 2, a message naming the argument, nothing created."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

CASES = [
    (["study", "--experiments", ","], "--experiments is empty"),
    (["study", "--workers", "0"], "--workers 0 must be at least 1"),
    (
        ["study", "--db", "/proc/none/study.sqlite", "--no-analysis"],
        "--db '/proc/none/study.sqlite'",
    ),
    (["demo", "--seed", "-1"], "--seed -1 must be an integer >= 0"),
    # Past a signed 64-bit integer the database refused it with a traceback, after creating
    # the tables.
    (["study", "--seed", str(2**63), "--db", "{tmp}/none.sqlite"], "--seed 9223372036854775808"),
    (["power", "--seed", str(2**63)], "must be an integer from 0 to 2**63 - 1"),
    (["serve", "--port", "99999"], "--port 99999 must be a TCP port"),
    (["export", "{tmp}/none.sqlite", "--out", "{tmp}/x"], "does not exist"),
    (["power", "--participants", "1,10"], "--participants 1 is below 2"),
    (["power", "--participants", "6,x"], "--participants '6,x' must be comma-separated"),
    (["power", "--replicates", "0"], "--replicates 0 must be a whole number >= 1"),
    (["power", "--hypotheses", "H1a,H3"], "names H3: choose from H1a, H1b, H2"),
    (["power", "--episodes", "1"], "--episodes 1 leaves no LH step after the warm-up"),
    # One experiment leaves nothing to compare: every power read 0.00, exit 0.
    (["power", "--experiments", "5"], "--experiments EXP-5: the tests compare experiments"),
    # A policy that cannot be read left --out (and its parents) behind.
    (["power", "--policy", "{tmp}/none.pt"], "is not a checkpoint file"),
    # pretrain checks its seed and --out before it trains (a bad --out lost the policy).
    (["pretrain", "--seed", "-1", "--steps", "2048"], "PretrainConfig.seed = -1 must be"),
    (["pretrain", "--steps", "2048", "--out", "{tmp}"], "is a folder: give a file name, e.g."),
    (
        ["pretrain", "--suboptimal", "--num-envs", "0", "--steps", "64"],
        "--suboptimal is a whole recipe (no operators, random starts, 64 × 32 steps per update, "
        "stop when solved): drop --num-envs",
    ),
    (["pretrain", "--suboptimal", "--seed", "-2", "--steps", "64"], "seed = -2 must be"),
    (["robot-demo", "--scripted", "--seed", "-1"], "--seed -1 must be an integer >= 0"),
    (["robot-demo", "--scripted", "--frame-period", "inf"], "--frame-period inf must be 0"),
    (["robot-demo", "--policy", "{tmp}"], "is a folder: give a checkpoint file"),
    # The arm stacked wide's six objects on the one spot of its storage cell, and said 6/6.
    (
        ["robot-demo", "--scripted", "--layout", "wide", "--out", "{tmp}/demo"],
        "its storage cell [0, -5] holds 1 object(s) side by side",
    ),
    # An empty value was read as "not given" (a study of the defaults ran, exit 0) or as the
    # current folder (analyze wrote its report there).
    (["study", "--study", ""], "--study '' is empty: give one, or leave --study out"),
    (["study", "--db="], "--db '' is empty"),
    (["study", "--stud", ""], "--study '' is empty"),  # an abbreviation, as argparse reads it
    (["export", "{tmp}/none.sqlite", "--ou="], "--out '' is empty"),
    (["analyze", "{tmp}/none.csv", "--out", ""], "--out '' is empty: give one (see"),
    # The folder was made before the input was checked, and stayed behind.
    (["study", "--layout", "nosuch"], "layout 'nosuch' is neither a shipped layout"),
    (["pretrain", "--steps", "2048", "--layout", "nosuch", "--out", "{tmp}/out/p.pt"], "nosuch"),
    (
        ["calibrate", "--from-db", "{tmp}/none.sqlite", "--out", "{tmp}/out/p.toml"],
        "--from-db '{tmp}/none.sqlite': no such file",
    ),
    (["calibrate", "--from-db", "{tmp}", "--out", "{tmp}/out/p.toml"], "is a folder: give"),
    # A read-only command given a sqlite:/// URL of a missing file created it, empty.
    (["analyze", "sqlite:///{tmp}/none.sqlite", "--out", "{tmp}/out"], "does not exist"),
    # Flags named by their flag, not the setting behind it.
    (["study", "--participants", "0"], "--participants 0 must be an integer >= 1"),
    (["pretrain", "--steps", "0", "--out", "{tmp}/out/p.pt"], "--steps 0 must be >= 1"),
    # A budget below one batch trained a whole batch (--steps 10 ran 2048 steps).
    (["pretrain", "--steps", "10"], "--steps 10 is less than one batch: the budget is spent a"),
    (["pretrain", "--degrade", "0.99", "--steps", "2048"], "--degrade 0.99 must be in (0, 0.95)"),
    (["pretrain", "--suboptimal", "--steps", "0"], "--steps 0 must be >= 1"),
    (["pretrain", "--encoder", "nosuch", "--steps", "2048"], "--encoder: encoder 'nosuch' is"),
    (
        ["calibrate", "--seeds", str(10**23), "--out", "{tmp}/out/p.toml"],
        "--seeds '100000000000000000000000' must be distinct integers from 0 to 2**63 - 1",
    ),
    # Flags that did nothing were accepted without a word.
    (
        ["calibrate", "--from-db", "{tmp}/none.sqlite", "--workers", "3", "--out", "{tmp}/o"],
        "--workers belongs to the search on target figures",
    ),
    (["power", "--ray-address", "x"], "--ray-address 'x' joins a Ray cluster, which only"),
    (["robot-demo", "--scripted", "--max-steps", "0"], "--max-steps 0 must be at least 1"),
]


def _argv(args: list[str], tmp_path: Path) -> tuple[list[str], Path]:
    out = tmp_path / "out"
    argv = [a.format(tmp=tmp_path) for a in args]
    if "--out" in argv or any(a.startswith("--out=") for a in argv):
        return argv, out
    if argv[0] in ("study", "power"):
        argv += ["--out", str(out), "--quiet"]
    return argv, out


def _nothing_created(out: Path, tmp_path: Path) -> bool:
    return not out.exists() and not (tmp_path / "none.sqlite").exists()


@pytest.mark.parametrize(("args", "message"), CASES, ids=[m for _, m in CASES])
def test_bad_input_exits_2_naming_the_argument(
    args: list[str],
    message: str,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    """Through :func:`shared_autonomy.cli.main`, the function the console script calls (one
    case goes through a real process below: each costs the package's imports)."""
    from shared_autonomy.cli import main

    monkeypatch.chdir(tmp_path)
    argv, out = _argv(args, tmp_path)
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    assert message.format(tmp=tmp_path) in err
    assert "Traceback" not in err
    assert _nothing_created(out, tmp_path)


def test_bad_input_on_the_real_command_line_exits_2_without_a_traceback(tmp_path: Path) -> None:
    args, message = CASES[6]  # power --participants 1,10
    argv, out = _argv(args, tmp_path)
    result = subprocess.run(
        [sys.executable, "-m", "shared_autonomy", *argv],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
        cwd=tmp_path,
    )
    assert result.returncode == 2, result.stderr
    assert message in result.stderr
    assert "Traceback" not in result.stderr
    assert _nothing_created(out, tmp_path)


def test_bench_lists_and_runs_a_benchmark() -> None:
    listed = subprocess.run(
        [sys.executable, "-m", "shared_autonomy", "bench", "--list"],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert listed.returncode == 0
    assert {"env_throughput", "study_wall", "decision_latency"} <= {
        line.split()[0] for line in listed.stdout.splitlines()
    }
    ran = subprocess.run(
        [sys.executable, "-m", "shared_autonomy", "bench", "shft_latency", "--quick", "--json"],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert ran.returncode == 0, ran.stderr
    import json

    figures = json.loads(ran.stdout.strip().splitlines()[-1])
    assert figures["single_p99_us"] > 0
    bad = subprocess.run(
        [sys.executable, "-m", "shared_autonomy", "bench", "nope"],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert bad.returncode == 2 and "benchmark 'nope' is unknown" in bad.stderr


def test_ctrl_c_in_any_command_exits_130_with_a_line_not_a_traceback(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from shared_autonomy.cli import export, main

    def interrupted(args: object) -> int:
        raise KeyboardInterrupt

    monkeypatch.setattr(export, "run", interrupted)
    assert main(["export", str(tmp_path / "study.sqlite"), "--out", str(tmp_path)]) == 130
    assert capsys.readouterr().err == "shared-autonomy export: interrupted\n"


def test_the_command_line_loads_without_torch() -> None:
    """``shared-autonomy --help`` (and a spawned worker, which imports the command line as its
    main module before it can ignore Ctrl-C) need not import torch: each command imports its
    own work when it runs."""
    code = "import sys, shared_autonomy.cli; print('torch' in sys.modules)"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "False"


@pytest.fixture
def read_only_database(tmp_path: Path, make_unwritable: Callable[[Path], None]) -> Path:
    """A study database its user cannot write."""
    from shared_autonomy.cli import main

    db = tmp_path / "study.sqlite"
    argv = ["study", "--participants", "1", "--episodes", "1", "--experiments", "1"]
    assert main([*argv, "--db", str(db), "--quiet", "--no-analysis"]) == 0
    make_unwritable(db)
    return db


def test_a_read_only_database_is_refused_before_anything_runs(
    read_only_database: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Resuming into it failed at its first write, with SQLite's traceback."""
    from shared_autonomy.cli import main

    before = read_only_database.read_bytes()
    argv = ["study", "--participants", "1", "--episodes", "2", "--experiments", "1"]
    assert main([*argv, "--db", str(read_only_database), "--quiet", "--no-analysis"]) == 2
    err = capsys.readouterr().err
    assert f"the file '{read_only_database}' is read-only" in err and "Traceback" not in err
    assert read_only_database.read_bytes() == before


def _dies_in_a_worker(spec: Any, *args: Any, **kwargs: Any) -> Any:
    """``execute_run``, which ends its process at once when that is a worker (as the out of
    memory killer or ``kill -9`` would)."""
    if os.getpid() != _PARENT["pid"]:
        os._exit(9)
    return _EXECUTE_RUN["run"](spec, *args, **kwargs)


_PARENT: dict[str, int] = {}
_EXECUTE_RUN: dict[str, Any] = {}


def test_a_worker_killed_from_outside_is_a_message_not_a_traceback(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from shared_autonomy.cli import main
    from shared_autonomy.pool import START_METHOD_VARIABLE
    from shared_autonomy.study import executors, run

    if sys.platform != "linux":
        pytest.skip("the forked worker inherits the patched run (Linux)")
    monkeypatch.setenv(START_METHOD_VARIABLE, "fork")
    _PARENT["pid"], _EXECUTE_RUN["run"] = os.getpid(), run.execute_run
    # Picklable by reference: the worker looks the function up under the same name.
    monkeypatch.setattr(_dies_in_a_worker, "__module__", run.__name__)
    monkeypatch.setattr(_dies_in_a_worker, "__qualname__", "execute_run")
    monkeypatch.setattr(run, "execute_run", _dies_in_a_worker)
    monkeypatch.setattr(executors, "execute_run", _dies_in_a_worker)
    argv = ["study", "--participants", "2", "--episodes", "1", "--experiments", "1,5"]
    db = tmp_path / "study.sqlite"
    code = main([*argv, "--workers", "2", "--db", str(db), "--quiet", "--no-analysis"])
    err = capsys.readouterr().err
    assert code == 1, err
    assert "a worker process ended unexpectedly" in err and "Traceback" not in err


def test_another_programs_sqlite_file_is_refused_and_left_as_it_was(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The study's tables were added to it, and its journal switched to WAL."""
    import sqlite3
    from contextlib import closing

    from shared_autonomy.cli import main

    db = tmp_path / "notes.sqlite"
    with closing(sqlite3.connect(db)) as con:
        con.execute("CREATE TABLE notes (text TEXT)")
        con.commit()
    before = db.read_bytes()
    argv = ["study", "--participants", "1", "--episodes", "1", "--experiments", "1"]
    assert main([*argv, "--db", str(db), "--quiet", "--no-analysis"]) == 2
    err = capsys.readouterr().err
    assert "is a SQLite database of something else (its tables: notes)" in err
    assert db.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == [db.name]


def test_reading_commands_leave_an_empty_file_as_it_was(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """SQLite would turn a 0-byte file into a database (4096 bytes) before refusing it."""
    from shared_autonomy.cli import main

    empty = tmp_path / "empty.sqlite"
    empty.touch()
    assert main(["export", str(empty), "--out", str(tmp_path / "x")]) == 2
    assert "is empty (0 bytes)" in capsys.readouterr().err
    assert empty.stat().st_size == 0
    assert main(["export", "foo://x", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "study database 'foo://x'" in err and "--db" not in err  # export has no --db
    plot = ["explain", "--state", "0,0", "--human-action", "L", "--prior", "0.25,0.25,0.25,0.25"]
    assert main([*plot, "--plot", str(tmp_path)]) == 2
    assert "is a folder: give the figure's file" in capsys.readouterr().err


def test_reading_a_database_leaves_its_journal_mode_as_it_was(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Every connection switched the file to WAL: an export of a database in another journal
    mode rewrote it (and made -wal/-shm files beside it)."""
    import sqlite3
    from contextlib import closing

    from shared_autonomy.cli import main

    db = tmp_path / "study.sqlite"
    argv = ["study", "--participants", "1", "--episodes", "1", "--experiments", "1"]
    assert main([*argv, "--db", str(db), "--quiet", "--no-analysis"]) == 0
    with closing(sqlite3.connect(db)) as con:  # as a copy or another tool may leave it
        assert con.execute("PRAGMA journal_mode=DELETE").fetchone() == ("delete",)
    before = db.read_bytes()
    assert main(["export", str(db), "--out", str(tmp_path / "export")]) == 0
    assert main(["analyze", str(db), "--lh-steps", "0", "--out", str(tmp_path / "report")]) == 0
    capsys.readouterr()
    assert db.read_bytes() == before
    assert sorted(p.name for p in tmp_path.glob("study.sqlite*")) == ["study.sqlite"]


@pytest.mark.parametrize(
    ("db", "message"),
    [
        ("postgres:/study", "looks like a URL with one slash after its scheme"),
        ("sqlite://", "is an in-memory database, which keeps nothing"),
        ("sqlite:///:memory:", "is an in-memory database, which keeps nothing"),
        (".", "is a folder: give the database file in it, e.g. 'study.sqlite'"),
    ],
)
def test_a_database_that_would_keep_nothing_or_land_elsewhere_is_refused(
    db: str, message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:  # fmt: skip
    """`postgres:/x` ran a SQLite study into ./postgres:/x; `sqlite://` ran the whole study in
    memory and printed how to resume it."""
    from shared_autonomy.cli import main

    monkeypatch.chdir(tmp_path)
    argv = ["study", "--participants", "1", "--episodes", "1", "--experiments", "1"]
    assert main([*argv, "--db", db, "--quiet", "--no-analysis"]) == 2
    assert message in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_a_database_password_is_not_printed() -> None:
    from shared_autonomy.store.url import shown_url

    assert (
        shown_url("postgresql://study:secret@127.0.0.1/db") == "postgresql://study:***@127.0.0.1/db"
    )
    assert shown_url("runs/study.sqlite") == "runs/study.sqlite"


@pytest.mark.parametrize("kind", ["sqlite", "os"])
def test_a_full_disk_is_a_message_not_a_traceback(
    kind: str, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """SQLite's "database or disk is full" reached the user as a traceback (exit 1)."""
    import errno
    import sqlite3

    from sqlalchemy.exc import OperationalError

    from shared_autonomy import cli
    from shared_autonomy.cli import export

    def full(args: object) -> int:
        if kind == "sqlite":
            raise OperationalError(
                "INSERT", {}, sqlite3.OperationalError("database or disk is full")
            )
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(export, "run", full)
    assert cli.main(["export", "study.sqlite", "--out", "x"]) == 1
    err = capsys.readouterr().err
    assert "the disk is full" in err and "rerun the same command" in err


def test_other_errors_are_not_taken_for_a_full_disk(monkeypatch: pytest.MonkeyPatch) -> None:
    from shared_autonomy import cli
    from shared_autonomy.cli import export

    def broken(args: object) -> int:
        raise RuntimeError("a bug")

    monkeypatch.setattr(export, "run", broken)
    with pytest.raises(RuntimeError, match="a bug"):
        cli.main(["export", "study.sqlite", "--out", "x"])


def test_pretrain_replaces_only_a_checkpoint(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A study file given as --out was overwritten by the checkpoint."""
    from shared_autonomy.cli import main

    study = tmp_path / "study.toml"
    study.write_text("[study]\nepisodes = 3\n")
    assert main(["pretrain", "--steps", "2048", "--out", str(study)]) == 2
    assert "exists and is not a policy checkpoint" in capsys.readouterr().err
    assert study.read_text() == "[study]\nepisodes = 3\n"


def test_a_text_file_given_as_a_policy_is_named_not_a_pickle(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """numpy's refusal ("…load it unsafely using allow_pickle=…") was passed on to the user."""
    from shared_autonomy.cli import main

    text = tmp_path / "notes.pt"
    text.write_text("not a policy\n")
    args = ["explain", "--state", "0,0", "--human-action", "L", "--policy", str(text)]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "is not a shared-autonomy checkpoint (not a zip archive)" in err
    assert "allow_pickle" not in err
