"""The study runner end to end: database contents, resume after SIGKILL, parallel engines."""

from __future__ import annotations

import json
import math
import os
import signal
import sqlite3
import subprocess
import sys
import time
import uuid
from contextlib import closing
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

from shared_autonomy.analysis import load_study
from shared_autonomy.buffer import Signal
from shared_autonomy.cli import main
from shared_autonomy.env import WorldTables, get_encoder, load_layout
from shared_autonomy.errors import ConfigError
from shared_autonomy.policy import Policy
from shared_autonomy.sppo import SPPOConfig
from shared_autonomy.store import StudyStore, export_study, read_study_frames
from shared_autonomy.study import (
    StudyConfig,
    execute_run,
    load_study_config,
    prepare_study,
    run_study,
)

VOLATILE = {
    "episode_id",
    "step_id",
    "update_id",
    "run_id",
    "id",
    "started_at",
    "finished_at",
    "duration_s",
    "stats",
}


@pytest.fixture(scope="module")
def policy_path(tmp_path_factory: pytest.TempPathFactory) -> str:
    tables = WorldTables.of(load_layout("paper"))
    policy = Policy(get_encoder("paper").size(tables), seed=7)
    return str(policy.save(tmp_path_factory.mktemp("policy") / "pi0.pt"))


def small(policy_path: str, **values: Any) -> StudyConfig:
    return StudyConfig(
        participants=2, episodes=3, experiments=("EXP-1", "EXP-5"), policy=policy_path, **values
    )


def comparable(db: str) -> dict[str, pd.DataFrame]:
    """The study's contents without ids, timestamps and timings, in a canonical order."""
    frames = read_study_frames(db)
    out = {}
    for name in ("episodes", "steps", "updates", "checkpoints", "questionnaire"):
        frame = frames[name].drop(columns=[c for c in frames[name].columns if c in VOLATILE])
        keys = [c for c in ("participant", "experiment", "lh_step", "step", "item") if c in frame]
        out[name] = frame.sort_values(keys).reset_index(drop=True)
    return out


def assert_same_study(a: str, b: str) -> None:
    left, right = comparable(a), comparable(b)
    for name in left:
        pd.testing.assert_frame_equal(left[name], right[name], check_dtype=False, obj=name)


@pytest.fixture(scope="module")
def serial_db(policy_path: str, tmp_path_factory: pytest.TempPathFactory) -> str:
    db = str(tmp_path_factory.mktemp("serial") / "study.sqlite")
    run_study(small(policy_path), db)
    return db


def test_end_to_end_row_counts_and_metrics_recomputed_from_steps(serial_db: str) -> None:
    counts = StudyStore(serial_db).counts()
    frames = read_study_frames(serial_db)
    episodes, steps = frames["episodes"], frames["steps"]
    assert counts["study"] == 1 and counts["participant"] == 2 and counts["run"] == 4
    assert counts["episode"] == 12 and counts["update"] == 12 and counts["checkpoint"] == 12
    assert (
        counts["questionnaire"] == 4 * 5
        and counts["step"] == len(steps) == episodes["episode_length"].sum()
    )
    assert set(frames["questionnaire"]["synthetic"]) == {True}
    for (participant, experiment, lh_step), group in steps.groupby(
        ["participant", "experiment", "lh_step"]
    ):
        row = episodes[
            (episodes.participant == participant)
            & (episodes.experiment == experiment)
            & (episodes.lh_step == lh_step)
        ].iloc[0]
        length = len(group)
        assert row.episode_length == length
        shown = (group.source != "human").sum()
        assert row.n_shown == shown
        assert row.satisfaction == pytest.approx((group.rating > 0).sum() / shown)
        assert row.override_rate == pytest.approx(group.override.sum() / shown)
        assert row.satisfaction_per_length == pytest.approx((group.rating > 0).sum() / length)
        assert row.override_rate_per_length == pytest.approx(group.override.sum() / length)
        assert row.task_return == pytest.approx(group.r1.sum())
        assert row.n_executed == (group.source != "overridden").sum()
        assert bool(row.success) == bool(group.terminated.any())
        assert list(group.step) == list(range(length))
        assert np.allclose(group.reward, group.r1 + 4 * group.r2 + 8 * group.r3 + 16 * group.r4)
    shft = steps[steps.source == "shft"]
    assert len(shft) and shft.experiment.eq("EXP-5").all()
    assert shft[["posterior_0", "likelihood_0", "goal_r"]].notna().all().all()


def test_export_writes_one_csv_per_table_with_the_promised_columns(
    serial_db: str, tmp_path: Path
) -> None:
    export_study(serial_db, tmp_path)
    steps = pd.read_csv(tmp_path / "steps.csv")
    episodes = pd.read_csv(tmp_path / "episodes.csv")
    for column in (
        "participant",
        "experiment",
        "lh_step",
        "step",
        "source",
        "action",
        "behaviour_prob",
        "r1",
        "r2",
        "r3",
        "r4",
        "reward",
        "override",
        "rating",
        "direct_action",
    ):
        assert column in steps.columns
    for column in (
        "participant",
        "experiment",
        "lh_step",
        "n_shown",
        "satisfaction",
        "override_rate",
        "satisfaction_per_length",
        "override_rate_per_length",
        "task_return",
        "episode_length",
        "success",
    ):
        assert column in episodes.columns
    assert set(steps.source) <= {"autonomy", "shft", "human", "next_best", "overridden"}
    assert set(steps.rating) <= {-1, 0, 1}
    for name in ("study", "participants", "runs", "updates", "checkpoints", "questionnaire"):
        assert (tmp_path / f"{name}.csv").is_file()
    # study.json is standard JSON, as other tools read it (JavaScript's JSON.parse and R's
    # jsonlite refuse a bare Infinity, which it held for the default target_kl = inf), and
    # the analysis reads that setting back as the float.
    text = (tmp_path / "study.json").read_text(encoding="utf-8")
    json.loads(text, parse_constant=_refuse_token)
    assert load_study(tmp_path).settings["sppo"]["target_kl"] == math.inf  # type: ignore[index]


def _refuse_token(token: str) -> None:
    raise AssertionError(f"{token} is not standard JSON")


OLD_NAMES = {
    "episode": {
        "n_executed": "executed",
        "n_positive": "positives",
        "n_negative": "negatives",
        "n_overrides": "overrides_count",
        "n_direct": "direct_actions",
        "n_shown": "shown",
        "override_rate": "overrides",
        "override_rate_per_length": "overrides_per_length",
    },
    "step": {"rating": "satisfaction"},
}
"""Today's column → the name the store wrote before issue 16's vocabulary (written out here,
not taken from ``store.upgrade``, so that a wrong map there fails this test)."""


def _columns(db: str | Path, table: str) -> set[str]:
    with closing(sqlite3.connect(db)) as con:
        return {row[1] for row in con.execute(f"PRAGMA table_info({table})")}


def _with_the_old_column_names(db: str, copy: Path) -> None:
    """``db`` copied as the store wrote it before the columns were renamed."""
    with closing(sqlite3.connect(db)) as source, closing(sqlite3.connect(copy)) as target:
        source.backup(target)
        for table, names in OLD_NAMES.items():
            for new, old in names.items():
                target.execute(f"ALTER TABLE {table} RENAME COLUMN {new} TO {old}")
        target.commit()


def _as_written_before_the_shown_column(db: str, copy: Path) -> None:
    """``db`` copied as the store wrote it before ``shown``: the old column names, satisfaction
    and overrides per episode length, and no ``shown`` or ``*_per_length`` columns."""
    _with_the_old_column_names(db, copy)
    with closing(sqlite3.connect(copy)) as target:
        target.execute(
            "UPDATE episode SET satisfaction = satisfaction_per_length, "
            "overrides = overrides_per_length"
        )
        for column in ("shown", "satisfaction_per_length", "overrides_per_length"):
            target.execute(f"ALTER TABLE episode DROP COLUMN {column}")
        target.commit()


def test_a_database_written_before_the_shown_column_reads_and_upgrades_to_the_same_metrics(
    serial_db: str, tmp_path: Path
) -> None:
    copy = tmp_path / "old.sqlite"
    _as_written_before_the_shown_column(serial_db, copy)
    expected = comparable(serial_db)["episodes"]
    assert "shown" not in _columns(copy, "episode")
    read = comparable(str(copy))["episodes"]  # read only: recomputed from the steps
    pd.testing.assert_frame_equal(read[expected.columns], expected, check_dtype=False)
    assert "shown" not in _columns(copy, "episode")
    data = load_study(str(copy))
    assert data.metrics[-2:] == ("satisfaction_per_length", "override_rate_per_length")
    StudyStore(copy).close()  # opened for writing: renamed, then the columns added, filled in
    assert {"n_shown", "override_rate", "n_overrides"} <= _columns(copy, "episode")
    upgraded = comparable(str(copy))["episodes"]
    pd.testing.assert_frame_equal(upgraded, expected, check_dtype=False)


def test_a_database_with_the_old_column_names_exports_analyses_and_upgrades_unchanged(
    serial_db: str, tmp_path: Path
) -> None:
    copy = tmp_path / "old.sqlite"
    _with_the_old_column_names(serial_db, copy)
    before = {table: _columns(copy, table) for table in OLD_NAMES}
    assert "positives" in before["episode"] and "satisfaction" in before["step"]
    # Read only: every file of the export equals the one of today's database, byte for byte
    # (today's headers, the same values), and the database is left as it was.
    export_study(serial_db, tmp_path / "new_export")
    export_study(copy, tmp_path / "old_export")
    for path in sorted((tmp_path / "new_export").glob("*.csv")):
        assert (tmp_path / "old_export" / path.name).read_bytes() == path.read_bytes(), path.name
    header = pd.read_csv(tmp_path / "old_export" / "episodes.csv", nrows=0).columns
    assert {"n_positive", "n_overrides", "override_rate", "n_shown"} <= set(header)
    assert "rating" in pd.read_csv(tmp_path / "old_export" / "steps.csv", nrows=0).columns
    for source, out in ((serial_db, "new_analysis"), (str(copy), "old_analysis")):
        assert main(["analyze", source, "--out", str(tmp_path / out), "--lh-steps", "1,2"]) == 0
    stats = (tmp_path / "new_analysis" / "stats.json").read_text()
    assert (tmp_path / "old_analysis" / "stats.json").read_text() == stats.replace(
        serial_db, str(copy)
    )
    assert '"override_rate"' in stats
    assert {table: _columns(copy, table) for table in OLD_NAMES} == before
    # Opened for writing, the columns are renamed in place, values untouched.
    StudyStore(copy).close()
    assert {table: _columns(copy, table) for table in OLD_NAMES} == {
        table: _columns(serial_db, table) for table in OLD_NAMES
    }
    assert_same_study(serial_db, str(copy))


def test_rerun_on_a_finished_database_changes_nothing(serial_db: str, policy_path: str) -> None:
    before = StudyStore(serial_db).counts()
    outcome = run_study(small(policy_path), serial_db)
    assert all(s.episodes == 0 for s in outcome.runs)
    assert StudyStore(serial_db).counts() == before


def test_a_different_study_on_the_same_database_is_refused(
    serial_db: str, policy_path: str
) -> None:
    with pytest.raises(ConfigError, match="already holds study"):
        run_study(small(policy_path, seed=1), serial_db)


def test_a_different_study_given_by_a_tilde_path_is_refused_unchanged(
    policy_path: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """``--db '~/s.sqlite'`` skipped the read-only refusal (``~`` not expanded), so an older
    database was brought to today's tables before the writer refused it."""
    monkeypatch.setenv("HOME", str(tmp_path))
    run_study(small(policy_path), tmp_path / "s.sqlite")
    with closing(sqlite3.connect(tmp_path / "s.sqlite")) as con:  # as an earlier version wrote it
        con.execute("ALTER TABLE step RENAME COLUMN rating TO satisfaction")
        con.commit()
        tables = con.execute("SELECT sql FROM sqlite_master ORDER BY name").fetchall()
    with pytest.raises(ConfigError, match="already holds study"):
        run_study(small(policy_path, seed=1), "~/s.sqlite")
    with closing(sqlite3.connect(tmp_path / "s.sqlite")) as con:
        assert con.execute("SELECT sql FROM sqlite_master ORDER BY name").fetchall() == tables


def test_an_interrupted_study_without_db_or_out_names_the_db_to_resume(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """ "Rerun the same command to resume" was false without --db and --out (``make demo``):
    the same command writes into a new ``runs/<timestamp>`` and starts over."""
    import shared_autonomy.study.runner as runner

    def interrupted(*args: Any, **kwargs: Any) -> Any:
        raise KeyboardInterrupt

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(runner, "run_study", interrupted)
    assert main(["study", "--participants", "2", "--episodes", "2", "--quiet"]) == 130
    out = capsys.readouterr().out
    shown = out.split("database: ", 1)[1].split("  ", 1)[0]
    assert f"rerun with --db {shown} to resume" in out
    assert "rerun the same command" not in out


def _rows(db: str, table: str, where: str = "1") -> int:
    """Rows in ``table`` (those ``where`` holds) of a SQLite file another process is writing
    (0 before it exists)."""
    if not Path(db).is_file():
        return 0
    try:
        with closing(sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=1.0)) as con:
            query = f'SELECT count(*) FROM "{table}" WHERE {where}'
            return int(con.execute(query).fetchone()[0])
    except sqlite3.OperationalError:  # the schema is not there yet
        return 0


def test_sigkill_at_random_points_then_resume_equals_uninterrupted(
    serial_db: str, policy_path: str, tmp_path: Path
) -> None:
    db = str(tmp_path / "killed.sqlite")
    command = [
        sys.executable,
        "-m",
        "shared_autonomy",
        "study",
        "--participants",
        "2",
        "--episodes",
        "3",
        "--experiments",
        "1,5",
        "--policy",
        policy_path,
        "--db",
        db,
        "--out",
        str(tmp_path),
        "--no-analysis",
        "--quiet",
    ]
    # Kill points by progress, not by wall time (a fast machine would finish before a timer):
    # three increasing shares of the uninterrupted study's steps, then a random few ms more.
    rng = np.random.default_rng(11)
    total = StudyStore(serial_db).counts()["step"]
    thresholds = np.sort(rng.uniform(0.05, 0.85, size=3)) * total
    kills = 0
    for threshold in thresholds:
        process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        while process.poll() is None and _rows(db, "step") < threshold:
            time.sleep(0.005)
        time.sleep(float(rng.uniform(0.0, 0.2)))
        if process.poll() is None:
            os.kill(process.pid, signal.SIGKILL)
            kills += 1
        process.wait()
    final = subprocess.run(command, capture_output=True, text=True, timeout=600, check=False)
    assert final.returncode == 0, final.stderr
    assert kills >= 2, kills
    assert_same_study(db, serial_db)


@pytest.mark.parametrize("workers", [1, 2])
def test_ctrl_c_stops_the_study_where_it_is_and_the_rerun_finishes_it(
    serial_db: str, policy_path: str, tmp_path: Path, workers: int
) -> None:
    """Ctrl-C at a terminal (SIGINT to the whole process group) with the progress bars drawn:
    the study stops, says how many episodes are stored and exits 130, without a traceback;
    the same command again finishes it as if it had never stopped. (It used to play on to
    the study's end, or with ``--workers`` every run not yet started, before a traceback.)"""
    db = str(tmp_path / "interrupted.sqlite")
    command = [
        sys.executable, "-m", "shared_autonomy", "study", "--participants", "2",
        "--episodes", "3", "--experiments", "1,5", "--policy", policy_path, "--db", db,
        "--out", str(tmp_path), "--no-analysis",
    ]  # fmt: skip
    complete = "status = 'complete'"
    process = subprocess.Popen(
        [*command, "--workers", str(workers)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # its own process group, as a terminal's foreground job
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    deadline = time.monotonic() + 300
    while process.poll() is None and _rows(db, "episode", complete) < 1:
        assert time.monotonic() < deadline, "no episode was stored in 300 s"
        time.sleep(0.005)
    os.killpg(process.pid, signal.SIGINT)
    stdout, stderr = process.communicate(timeout=300)
    assert process.returncode == 130, stderr
    assert "Traceback" not in stderr, stderr
    stored = _rows(db, "episode", complete)
    assert 1 <= stored < 12  # it stopped: every run had episodes to go when the signal came
    assert f"interrupted: {stored} episodes are stored in {db}; rerun the same command" in stdout
    again = subprocess.run([*command, "--quiet"], capture_output=True, text=True, timeout=600)
    # (one process: what a rerun resumes does not depend on how the stopped one ran)
    assert again.returncode == 0, again.stderr
    assert_same_study(db, serial_db)


def test_step_by_step_commits_equal_the_whole_episode_ones(
    serial_db: str, policy_path: str, tmp_path: Path
) -> None:
    """A simulated participant's episode is written in one transaction; given an operator (as
    the console gives its WebOperator) every step is committed as it happens. Same rows."""
    db = str(tmp_path / "per_step.sqlite")
    store, _, specs = prepare_study(small(policy_path), db)
    store.close()
    for spec in specs:
        execute_run(spec, operator=spec.participant.operator())
    assert_same_study(db, serial_db)


def _last_states(db: str) -> dict[int, tuple[int, bytes, bytes]]:
    """Per run: the LH step, state and policy bytes of its last stored checkpoint."""
    from sqlalchemy import select

    from shared_autonomy.store import schema

    store = StudyStore(db)
    try:
        with store.session() as s:
            runs = s.scalars(select(schema.Run.id).order_by(schema.Run.id)).all()
        states = {run: store.last_state(run) for run in runs}
    finally:
        store.close()
    assert states, f"{db} holds no run"
    return {run: state for run, state in states.items() if state is not None}


def assert_same_without_steps(db: str, full: str) -> None:
    """``db`` (``--steps none``) holds what ``full`` (every step) does but the steps and
    the earlier checkpoints: the same metrics, updates, answers and each run's last state."""
    lean, every = comparable(db), comparable(full)
    for name in ("episodes", "updates", "questionnaire"):
        pd.testing.assert_frame_equal(lean[name], every[name], check_dtype=False, obj=name)
    assert _last_states(db) == _last_states(full)


def test_steps_none_stores_each_run_whole_with_its_last_checkpoint(
    serial_db: str, policy_path: str, tmp_path: Path
) -> None:
    db = str(tmp_path / "lean.sqlite")
    run_study(small(policy_path), db, steps="none")
    counts = StudyStore(db).counts()
    assert counts["episode"] == 12 and counts["update"] == 12 and counts["step"] == 0
    assert counts["checkpoint"] == 4  # one per run: after its last episode
    assert len(read_study_frames(db)["steps"]) == 0
    assert {step for step, *_ in _last_states(db).values()} == {2}
    assert_same_without_steps(db, serial_db)


class _Crash(Exception):
    """Stands for a crash (SIGKILL, power cut) in the middle of a run."""


_RUNS_HERE = {"n": 0}


def _failing_at_the_second_run(spec: Any, **kwargs: Any) -> Any:
    """``execute_run``, failing at a process's second run (it pickles, by name, into the
    spawned processes too, each with its own count)."""
    _RUNS_HERE["n"] += 1
    if _RUNS_HERE["n"] == 2:
        raise _Crash
    return execute_run(spec, **kwargs)


def test_steps_none_interrupted_mid_run_resumes_to_the_uninterrupted_study(
    serial_db: str, policy_path: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A run stored whole loses, when interrupted, only itself: the rerun replays it from its
    start to the same figures. (Resuming a ``--steps all`` study with ``--steps none`` is
    refused: see test_a_study_is_resumed_storing_what_it_began_storing.)"""
    from shared_autonomy.sppo import SharedPPO

    db = str(tmp_path / "crashed.sqlite")
    update, calls = SharedPPO.update, {"n": 0}

    def crashing(self: SharedPPO, *args: Any, **kwargs: Any) -> Any:
        calls["n"] += 1
        if calls["n"] == 5:  # the second episode of the second run
            raise _Crash
        return update(self, *args, **kwargs)

    monkeypatch.setattr(SharedPPO, "update", crashing)
    with pytest.raises(_Crash):
        run_study(small(policy_path), db, steps="none")
    monkeypatch.setattr(SharedPPO, "update", update)
    assert StudyStore(db).counts()["episode"] == 3  # the first run, stored whole
    run_study(small(policy_path), db, steps="none")
    assert_same_without_steps(db, serial_db)


@pytest.mark.parametrize("method", ["fork", "spawn"])
def test_two_workers_equal_serial(
    serial_db: str, policy_path: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, method: str
) -> None:
    """Forked (a copy of this process, made with the study's database open here: its
    connections are closed first) or spawned, a worker's runs are the serial ones."""
    from shared_autonomy.pool import START_METHOD_VARIABLE

    if method == "fork" and sys.platform != "linux":
        pytest.skip("workers fork on Linux only")
    monkeypatch.setenv(START_METHOD_VARIABLE, method)
    db = str(tmp_path / "workers.sqlite")
    run_study(small(policy_path), db, workers=2)
    assert_same_study(db, serial_db)


def test_a_run_failing_with_workers_stops_the_study_and_the_rerun_finishes_it(
    serial_db: str, policy_path: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """With ``--workers 2`` this process runs runs beside the spawned one; when one of its
    runs fails, no run starts after it, the spawned process is ended, the error reaches the
    caller, and a rerun finishes the study as if nothing had failed."""
    from shared_autonomy.study import executors

    db = str(tmp_path / "failed.sqlite")
    _RUNS_HERE["n"] = 0
    monkeypatch.setattr(executors, "execute_run", _failing_at_the_second_run)
    with pytest.raises(_Crash):
        run_study(small(policy_path), db, workers=2)
    monkeypatch.setattr(executors, "execute_run", execute_run)
    assert StudyStore(db).counts()["episode"] < 12
    run_study(small(policy_path), db, workers=2)
    assert_same_study(db, serial_db)


def test_ray_backend_equals_serial(serial_db: str, policy_path: str, tmp_path: Path) -> None:
    pytest.importorskip("ray")
    db = str(tmp_path / "ray.sqlite")
    run_study(small(policy_path), db, workers=2, backend="ray")
    assert_same_study(db, serial_db)


def test_the_study_makes_its_pool_before_its_progress_thread_starts(
    serial_db: str, policy_path: str, tmp_path: Path, pool_births: Any
) -> None:
    """The progress bars poll from a thread of their own; the pool is made before it (and
    before the dispatcher's), so on Linux the workers still fork."""
    import threading

    from shared_autonomy.study import executors

    before = threading.active_count()
    pool_births.watch(executors)
    polled: list[bool] = []

    def progress(store: StudyStore, specs: Any, done: Any) -> None:
        while not done():
            polled.append(store.counts()["episode"] >= 0)
            time.sleep(0.05)

    db = str(tmp_path / "bars.sqlite")
    run_study(small(policy_path), db, workers=2, progress=progress)
    assert pool_births.made == [(before, pool_births.forked_if_alone(before))]
    assert polled and all(polled)
    assert_same_study(db, serial_db)


def test_a_bad_start_method_exits_2_naming_it_before_anything_is_stored(
    policy_path: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from shared_autonomy.cli import main
    from shared_autonomy.pool import START_METHOD_VARIABLE

    monkeypatch.setenv(START_METHOD_VARIABLE, "forkserver")
    db = tmp_path / "a.sqlite"
    with pytest.raises(ConfigError, match="SHARED_AUTONOMY_START_METHOD='forkserver'"):
        run_study(small(policy_path), str(db), workers=2)
    args = ["study", "--participants", "1", "--episodes", "1", "--experiments", "1"]
    args += ["--policy", policy_path, "--db", str(db), "--workers", "2"]
    assert main([*args, "--out", str(tmp_path), "--no-analysis", "--quiet"]) == 2
    assert not db.exists()
    run_study(small(policy_path), str(db))  # one process: no worker to start


def test_the_ray_backend_without_ray_names_the_extra_and_exits_2(
    policy_path: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from shared_autonomy.cli import main
    from shared_autonomy.errors import DependencyNotInstalled

    monkeypatch.setitem(sys.modules, "ray", None)  # import ray fails as if not installed
    with pytest.raises(DependencyNotInstalled, match=r"shared-autonomy\[ray\]"):
        run_study(small(policy_path), str(tmp_path / "a.sqlite"), backend="ray")
    args = ["study", "--participants", "1", "--episodes", "1", "--experiments", "1"]
    args += ["--policy", policy_path, "--db", str(tmp_path / "b.sqlite"), "--backend", "ray"]
    assert main([*args, "--out", str(tmp_path), "--no-analysis", "--quiet"]) == 2


def test_a_study_that_stops_early_raises_study_incomplete(
    policy_path: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from shared_autonomy.errors import StudyIncomplete
    from shared_autonomy.study import executors

    monkeypatch.setattr(executors, "run_serial", lambda specs, store, progress: [])
    with pytest.raises(StudyIncomplete, match="rerun to resume it"):
        run_study(small(policy_path), str(tmp_path / "a.sqlite"))


def test_postgresql_store_equals_sqlite(
    serial_db: str, policy_path: str, postgres_url: str
) -> None:
    import psycopg

    name = f"study_{uuid.uuid4().hex[:8]}"
    with psycopg.connect(
        postgres_url.replace("postgresql://", "postgresql://", 1), autocommit=True
    ) as c:
        c.execute(f"CREATE DATABASE {name}")
    url = postgres_url.rsplit("/", 1)[0] + f"/{name}"
    run_study(small(policy_path), url)
    assert_same_study(url, serial_db)
    assert StudyStore(url).counts() == StudyStore(serial_db).counts()


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[study]\nparticipants = 0\n", r"field 'participants' = 0 must be an integer >= 1"),
        ("[study]\nexperiments = ['EXP-7']\n", r"experiment 'EXP-7' is unknown"),
        ("[study]\ncolour = 'red'\n", r"unknown field 'study\.colour'"),
        ("[sppo]\nlearning_rate = -1.0\n", r"in \[sppo\]: SPPOConfig\.learning_rate = -1\.0"),
        ("[sppo]\nlr = 0.1\n", r"unknown field 'sppo\.lr'"),
        ("[sppo]\nlearning_rate = inf\n", r"learning_rate = inf must be a finite positive"),
        ("[sppo]\nplateau_tol = inf\n", r"plateau_tol = inf must be finite"),
        ("[inference]\naccumulate = 'no'\n", r"'inference\.accumulate' = 'no' must be true or"),
        ("[buffer]\ncapacity = 1.5\n", r"BufferConfig\.capacity = 1\.5 must be an integer"),
        (
            "[sppo]\nlearning_rate = '1e-3'\n",
            r"'sppo\.learning_rate' = '1e-3' must be a number \(wr",
        ),
        ("[sppo]\nlearning_rate = true\n", r"'sppo\.learning_rate' = True must be a number"),
        (
            "[buffer]\npriority_exponent = '0.6'\n",
            r"'buffer\.priority_exponent' = '0\.6' must be a",
        ),
        ("[sppo]\nseed = 3\n", r"'sppo\.seed' = 3 is not a setting of a study: .* \[study\] seed"),
        (
            "[population]\nrationality = [0.0, inf]\n",
            r"'rationality' = \[0\.0, inf\]: give \[low, high\] with 0 <= low <= high, a finite",
        ),
        (
            "[arbitration.blend]\nconfidence_low = '0.4'\n",
            r"arbitration 'blend': field 'confidence_low' = '0\.4' must be a number",
        ),
        (
            "[arbitration.adapting-marginal]\nhazard = 5.0\n",
            r"arbitration 'adapting-marginal': hazard = 5\.0 must be a probability",
        ),
        (
            "[arbitration.adapting-marginal]\nbeta = nan\n",
            r"arbitration 'adapting-marginal': beta = nan must be a finite number",
        ),
        ("[extra]\n", r"unknown section \[extra\]"),
        ("[study]\nseed = 'x'\n", r"field 'study\.seed' = 'x' must be int"),
        ("[study\n", r"not valid TOML"),
        ("[population]\nleniency = [0.6, 0.2]\n", r"'leniency' = \[0\.6, 0\.2\]"),
        ("[population]\nleniency = 'high'\n", r"'leniency' = 'high' is not a range"),
        ("[population]\narc_first_share = 2.0\n", r"'arc_first_share' = 2\.0"),
        ("[buffer]\nbase_priority = { loud = 1.0 }\n", r"unknown signal kind 'loud'"),
    ],
)
def test_bad_study_file_names_the_field(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "study.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=message):
        load_study_config(path)


def test_an_sppo_seed_given_in_code_is_refused_as_in_a_study_file() -> None:
    """It was ignored without a word (each run's seed is derived from the study's)."""
    with pytest.raises(ConfigError, match=r"'sppo\.seed' = 7 is not a setting .* study's 'seed'"):
        StudyConfig(sppo=SPPOConfig(seed=7))
    assert StudyConfig(sppo=SPPOConfig(seed=0, learning_rate=1e-3)).sppo.learning_rate == 1e-3


def test_a_study_file_that_is_a_folder_or_not_utf8_is_named(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"is a folder: give the study's \.toml file"):
        load_study_config(tmp_path)
    latin = tmp_path / "latin.toml"
    latin.write_bytes('[study]\nname = "caf\xe9"\n'.encode("latin-1"))
    with pytest.raises(ConfigError, match=r"latin\.toml' is not UTF-8 text \(byte 19\)"):
        load_study_config(latin)


def test_bad_study_file_on_the_command_line_exits_2(tmp_path: Path) -> None:
    path = tmp_path / "study.toml"
    path.write_text("[study]\nepisodes = -3\n")
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "shared_autonomy",
            "study",
            "--study",
            str(path),
            "--out",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert result.returncode == 2
    assert "field 'episodes' = -3" in result.stderr


def test_study_file_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "study.toml"
    path.write_text(
        "[study]\nname = 'mine'\nseed = 3\nexperiments = ['EXP-5', 'exp1']\n"
        "[sppo]\nlearning_rate = 0.0005\n[inference]\nbeta = -1.0\n"
        "[population]\nleniency = [0.1, 0.3]\n"
        "[buffer]\nbase_priority = { positive_rating = 0.0 }\n"
    )
    config = load_study_config(path)
    assert config.name == "mine" and config.seed == 3 and config.experiments == ("EXP-5", "EXP-1")
    assert config.sppo.learning_rate == 0.0005 and config.inference.beta == -1.0
    assert config.population.leniency == (0.1, 0.3)
    assert config.buffer.base_priority[Signal.POSITIVE_RATING] == 0.0


def test_a_study_can_drive_the_simulated_arm(policy_path: str, tmp_path: Path) -> None:
    pytest.importorskip("mujoco")
    config = StudyConfig(
        participants=1, episodes=1, experiments=("EXP-3",), policy=policy_path, robot="mujoco"
    )
    db = str(tmp_path / "arm.sqlite")
    run_study(config, db)
    grid_db = str(tmp_path / "grid.sqlite")
    run_study(config.with_overrides(robot="grid"), grid_db)
    # The arm executes the same decisions: the recorded study is the same.
    left, right = comparable(db), comparable(grid_db)
    pd.testing.assert_frame_equal(left["steps"], right["steps"], check_dtype=False)


def test_a_layout_without_a_shipped_policy_gets_one_pretrained_and_cached(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from shared_autonomy.policy import Policy as Loaded

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    config = StudyConfig(participants=1, episodes=1, experiments=("EXP-1",), layout="lab")
    run_study(config, str(tmp_path / "a.sqlite"))
    [cached] = (tmp_path / "cache" / "shared-autonomy").glob(
        "base_policy_lab_*_seed0_suboptimal.pt"
    )
    policy = Loaded.load(cached)
    assert policy.layout_name == "lab"
    assert policy.metadata["trainer"] == "shared_autonomy.suboptimal"
    before = cached.stat().st_mtime_ns
    run_study(config, str(tmp_path / "b.sqlite"))  # the cache serves the second study
    assert cached.stat().st_mtime_ns == before
    frames = read_study_frames(str(tmp_path / "b.sqlite"))
    assert frames["study"]["settings"]["policy sha256"] == policy.weights_sha256()
    assert bool(frames["episodes"]["success"].all())


def test_export_writes_parquet_beside_csv_where_pyarrow_is_installed(
    serial_db: str, tmp_path: Path
) -> None:
    pytest.importorskip("pyarrow")
    export_study(serial_db, tmp_path)
    for name in ("episodes", "steps", "questionnaire"):
        from_csv = pd.read_csv(tmp_path / f"{name}.csv")
        from_parquet = pd.read_parquet(tmp_path / f"{name}.parquet")
        assert list(from_parquet.columns) == list(from_csv.columns)
        assert len(from_parquet) == len(from_csv)


def test_an_export_removes_the_earlier_exports_files_it_does_not_write(
    serial_db: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Parquet files of an export made while pyarrow was installed stayed beside a later
    CSV-only export, with the earlier figures; a file no export writes is left alone."""
    import importlib.util

    (tmp_path / "steps.parquet").write_bytes(b"an earlier export's")
    (tmp_path / "notes.txt").write_text("mine")
    find_spec = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util,
        "find_spec",
        lambda name, *a: None if name == "pyarrow" else find_spec(name, *a),
    )
    names = {p.name for p in export_study(serial_db, tmp_path)}
    assert {p.name for p in tmp_path.iterdir()} == names | {"notes.txt"}
    assert not any(name.endswith(".parquet") for name in names)


def test_an_interrupted_export_leaves_the_earlier_export_as_it_was(
    serial_db: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Files were written in place: stopped in steps.csv, the folder held a new episodes.csv,
    a cut steps.csv and the old rest, and analyze read it as one study."""
    export_study(serial_db, tmp_path)
    for path in tmp_path.iterdir():  # an earlier export, of other figures
        path.write_bytes(f"earlier {path.name}".encode())
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    write = pd.DataFrame.to_csv

    def stopped(frame: pd.DataFrame, path: Any, *args: Any, **kwargs: Any) -> Any:
        if Path(path).name == "steps.csv":
            raise KeyboardInterrupt
        return write(frame, path, *args, **kwargs)

    monkeypatch.setattr(pd.DataFrame, "to_csv", stopped)
    with pytest.raises(KeyboardInterrupt):
        export_study(serial_db, tmp_path)
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before  # no staging left


def test_reading_a_missing_or_empty_database_is_refused_and_creates_nothing(tmp_path: Path) -> None:
    missing = tmp_path / "none" / "study.sqlite"
    with pytest.raises(ConfigError, match="does not exist"):
        read_study_frames(str(missing))
    assert not missing.parent.exists()
    empty = tmp_path / "empty.sqlite"
    empty.touch()
    with pytest.raises(ConfigError, match=r"is empty \(0 bytes\)"):
        export_study(str(empty), tmp_path / "out")
    assert empty.stat().st_size == 0
    result = subprocess.run(
        [sys.executable, "-m", "shared_autonomy", "export", str(missing), "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert result.returncode == 2 and "does not exist" in result.stderr


def test_resuming_with_other_settings_or_another_world_is_refused(
    serial_db: str, policy_path: str, tmp_path: Path
) -> None:
    from shared_autonomy.sppo import SPPOConfig

    with pytest.raises(ConfigError, match=r"settings = \{sppo\.learning_rate: 0\.001\}, not"):
        run_study(small(policy_path, sppo=SPPOConfig(learning_rate=0.5)), serial_db)
    moved = tmp_path / "paper.toml"  # named like the shipped layout, one tree moved
    moved.write_text(
        'name = "paper"\n[grid]\nrings = 4\nsectors = [-3, 6]\n'
        "[task]\nstart = [0, 0]\nobjects = [[1, 1], [1, 0], [2, 4]]\nstorage = [0, -2]\n"
    )
    with pytest.raises(ConfigError, match="layout_sha256"):
        run_study(small(policy_path, layout=str(moved)), serial_db)


def test_the_shipped_policy_serves_only_the_shipped_world(policy_path: str, tmp_path: Path) -> None:
    from shared_autonomy.study.runner import ships_base_policy

    moved = tmp_path / "paper.toml"
    moved.write_text(
        'name = "paper"\n[grid]\nrings = 5\nsectors = [-3, 6]\n'
        "[task]\nstart = [0, 0]\nobjects = [[1, 1], [1, 0], [1, 4]]\nstorage = [0, -2]\n"
    )
    assert ships_base_policy("paper") and not ships_base_policy(str(moved))
    with pytest.raises(ConfigError, match="reads observations of width 47"):
        run_study(small(policy_path, layout=str(moved)), str(tmp_path / "x.sqlite"))


def test_running_a_study_does_not_load_pandas() -> None:
    """A study's runs (and a spawned worker process, or a Ray task, that runs them) write
    without pandas, about half a second of imports: the store's export loads it when asked for
    (``from shared_autonomy.store import export_study`` still works, as the tests above use)."""
    code = "import sys, shared_autonomy.study.runner; print('pandas' in sys.modules)"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "False"


def test_a_study_is_resumed_storing_what_it_began_storing(policy_path: str, tmp_path: Path) -> None:
    """``--steps`` is kept with the settings: resumed the other way, some participants' runs
    held every step and the others none, silently. A database written before it was kept
    resumes either way."""
    config = small(policy_path)
    db = tmp_path / "study.sqlite"
    prepare_study(config, db, record_steps=False)[0].close()
    with pytest.raises(ConfigError, match=r"settings = \{steps: 'none'\}, not \{steps: 'all'\}"):
        run_study(config, db, steps="all")
    with closing(sqlite3.connect(db)) as con:  # as an earlier version stored the settings
        (text,) = con.execute("SELECT settings FROM study").fetchone()
        settings = json.loads(text)
        assert settings.pop("steps") == "none"
        con.execute("UPDATE study SET settings = ?", (json.dumps(settings),))
        con.commit()
    run_study(config, db, steps="all")
    assert StudyStore(db).counts()["step"] > 0
