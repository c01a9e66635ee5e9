"""``shared-autonomy calibrate``'s bad input: exit code 2, a message naming it, nothing written."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from shared_autonomy.calibration import PAPER_EXP1, SearchConfig, Target, parse_target
from shared_autonomy.cli import main
from shared_autonomy.errors import ConfigError
from shared_autonomy.study import StudyConfig, run_study

REFUSED = [
    (["--target", "EXP-1:happiness=0.4"], "metric 'happiness' is unknown; choose one of"),
    (["--target", "EXP-1:overrides=0.07"], "metric 'overrides' is now called 'override_rate'"),
    (["--target", "EXP-9:satisfaction=0.4"], "experiment 'EXP-9' is unknown; choose one of"),
    (["--target", "EXP-1:satisfaction=1.4"], "value 1.4 is outside [0, 1]"),
    (["--target", "EXP-1:override_rate=-0.1"], "value -0.1 is outside [0, 1]"),
    (["--target", "EXP-1:override_rate=nan"], "value nan is outside [0, 1]"),
    (["--target", "EXP-1:override_rate=lots"], "value 'lots' is not a number"),
    (["--target", "EXP-1 satisfaction 0.4"], "is malformed: give EXPERIMENT:METRIC=VALUE"),
    (
        ["--target", "EXP-1:satisfaction=0.4", "--target", "exp1:satisfaction=0.5"],
        "--target EXP-1:satisfaction is given twice",
    ),
    (["--fit", "satisfaction"], "--fit 'satisfaction' is malformed: give METRIC=PARAMETER"),
    (["--fit", "happiness=leniency"], "--fit happiness=leniency: metric 'happiness' is unknown"),
    (
        ["--fit", "satisfaction=rationality"],
        "'rationality' cannot be fitted to satisfaction; choose one of: arc_first_share, leniency",
    ),
    (
        ["--fit", "satisfaction=leniency", "--fit", "satisfaction=arc_first_share"],
        "--fit satisfaction is given twice",
    ),
    (
        ["--fit", "satisfaction=leniency", "--target", "EXP-1:override_rate=0.07"],
        "--fit satisfaction=leniency: no --target names satisfaction",
    ),
    (
        ["--from-db", "{tmp}/none.sqlite", "--fit", "satisfaction=leniency"],
        "--fit belongs to the search on target figures",
    ),
    (["--seeds", "0,x"], "--seeds '0,x' must be distinct integers >= 0"),
    (["--seeds", "1,1"], "--seeds '1,1' must be distinct integers from 0 to 2**63 - 1"),
    (["--lh-step", "-1"], "--lh-step -1 must be an integer >= 0"),
    (["--participants", "0"], "--participants 0 must be an integer >= 1"),
    (["--maxfev", "0"], "--maxfev 0 must be an integer >= 1"),
    (["--workers", "0"], "--workers 0 must be at least 1"),
    (["--layout", "paper"], "--layout belongs to --from-db"),
    (["--study", "{tmp}/none.toml"], "--study '{tmp}/none.toml': no such file"),
    (["--from-db", "{tmp}/none.sqlite"], "--from-db '{tmp}/none.sqlite': no such file"),
    (
        ["--from-db", "{tmp}/none.sqlite", "--target", "EXP-1:satisfaction=0.4"],
        "--target belongs to the search on target figures",
    ),
]


@pytest.mark.parametrize(("args", "message"), REFUSED, ids=[m for _, m in REFUSED])
def test_bad_input_exits_2_naming_it(
    args: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "population.toml"
    argv = [a.format(tmp=tmp_path) for a in args]
    assert main(["calibrate", "--out", str(out), *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("shared-autonomy calibrate: error: ")
    assert message.format(tmp=tmp_path) in err and "Traceback" not in err
    if argv[0] == "--target":  # the refused target is named as given
        assert f"--target {argv[-1]!r}" in err or "given twice" in err
    assert not out.exists()


@pytest.fixture(scope="module")
def simulated_db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One simulated participant, one EXP-1 episode: a database with no human participant."""
    db = tmp_path_factory.mktemp("simulated") / "study.sqlite"
    config = StudyConfig(experiments=("EXP-1",), participants=1, episodes=1)
    run_study(config, db)
    return db


def test_a_database_without_human_participants_is_refused(
    simulated_db: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "population.toml"
    assert main(["calibrate", "--from-db", str(simulated_db), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"--from-db {str(simulated_db)!r} has no participant of kind 'human'" in err
    assert "kinds there: simulated" in err and "shared-autonomy serve" in err
    assert not out.exists()


def test_an_output_folder_is_refused_before_any_work(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["calibrate", "--out", str(tmp_path), "--maxfev", "1"]) == 2
    assert "is a folder: give a file name" in capsys.readouterr().err


def test_an_output_that_is_not_a_calibrations_is_never_replaced(
    simulated_db: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``--out`` naming the database read (or a study file) used to be overwritten by the
    section: a database of real people became a 1 KB TOML file."""
    before = simulated_db.read_bytes()
    assert main(["calibrate", "--from-db", str(simulated_db), "--out", str(simulated_db)]) == 2
    assert "exists and is not a calibration's output" in capsys.readouterr().err
    assert simulated_db.read_bytes() == before
    study = tmp_path / "my_study.toml"
    study.write_text('[study]\nname = "mine"\n[inference]\nbeta = -2.0\n', encoding="utf-8")
    command = ["calibrate", "--study", str(study), "--out", str(study), "--maxfev", "1"]
    assert main(command) == 2
    assert "never a study file or a database" in capsys.readouterr().err
    assert study.read_text(encoding="utf-8").startswith("[study]")


def test_a_calibrations_own_earlier_output_is_replaced(tmp_path: Path) -> None:
    from shared_autonomy.calibration.fragment import write_fragment
    from shared_autonomy.operators.population import PopulationConfig

    out = tmp_path / "population.toml"
    header = ["Simulated participants calibrated on target figures (a test)."]
    write_fragment(out, header, PopulationConfig())
    text = write_fragment(out, header, PopulationConfig(leniency=(0.2, 0.4)))
    assert out.read_text(encoding="utf-8") == text and "leniency = [0.2, 0.4]" in text


def test_targets_parse_into_experiment_metric_and_value() -> None:
    assert parse_target(" exp-5 : override_rate_per_length = 0.007") == Target(
        "EXP-5", "override_rate_per_length", 0.007
    )
    assert str(parse_target("EXP-1:satisfaction=0.423")) == "EXP-1:satisfaction=0.423"
    assert SearchConfig().targets == PAPER_EXP1
    assert [str(t) for t in PAPER_EXP1] == ["EXP-1:satisfaction=0.423", "EXP-1:override_rate=0.073"]


def test_the_targets_decide_which_centres_are_searched() -> None:
    assert SearchConfig().searched == ("arc_first_share", "override_propensity")
    # A share moves itself, clipped to [0, 1] and rounded; the other parameters stay.
    default = SearchConfig()
    shared = default.population([0.31234, 0.2])
    assert shared.arc_first_share == 0.312 and shared.leniency == default.base.population.leniency
    assert default.population([1.7, 0.2]).arc_first_share == 1.0
    assert default.start()[0] == default.base.population.arc_first_share
    # --fit picks another lever; the command spells out only what differs from the defaults.
    lenient = SearchConfig(fit=(("satisfaction", "leniency"),))
    assert lenient.searched == ("leniency", "override_propensity")
    assert lenient.levers_given == (("satisfaction", "leniency"),)
    assert SearchConfig(fit=(("satisfaction", "arc_first_share"),)).levers_given == ()
    only_overrides = SearchConfig(targets=(parse_target("EXP-5:override_rate=0.007"),))
    assert only_overrides.searched == ("override_propensity",)
    assert only_overrides.study(only_overrides.base.population, 3).experiments == ("EXP-5",)
    assert only_overrides.study(only_overrides.base.population, 3).episodes == 2
    # A centre moves the range, keeping its half-width, clipped to [0, 1] and rounded.
    base = SearchConfig().base.population
    half = [(high - low) / 2 for low, high in (base.leniency, base.override_propensity)]
    moved = lenient.population([0.9, 0.01])
    assert moved.leniency == (round(0.9 - half[0], 3), 1.0)
    assert moved.override_propensity == (0.0, round(0.01 + half[1], 3))
    assert lenient.population([0.9, 0.5]).override_propensity == (
        round(0.5 - half[1], 3),
        round(0.5 + half[1], 3),
    )
    with pytest.raises(ConfigError, match="targets is empty"):
        SearchConfig(targets=())


def test_a_target_made_in_code_is_checked_too() -> None:
    with pytest.raises(ConfigError, match="experiment 'EXP-7' is unknown"):
        Target("EXP-7", "satisfaction", 0.5)
    with pytest.raises(ConfigError, match="metric 'task_return' is unknown"):
        Target("EXP-1", "task_return", 0.5)
    with pytest.raises(ConfigError, match=r"value 2\.0 must be a rate in \[0, 1\]"):
        Target("EXP-1", "override_rate", 2.0)


def test_ctrl_c_during_a_search_says_so_and_writes_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import shared_autonomy.calibration as calibration

    def interrupted(*args: object, **kwargs: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(calibration, "calibrate_to_targets", interrupted)
    out = tmp_path / "population.toml"
    assert main(["calibrate", "--out", str(out), "--quiet"]) == 130
    assert f"interrupted: nothing was written to {out}" in capsys.readouterr().out
    assert not out.exists()


def test_the_workers_fork_though_the_progress_bar_is_drawn(
    tmp_path: Path, pool_births: Any, capsys: pytest.CaptureFixture[str]
) -> None:
    """The bar starts once the seeds' pool is up, so on Linux its workers fork."""
    import threading

    from shared_autonomy.calibration import targets

    before = threading.active_count()
    pool_births.watch(targets)
    out = tmp_path / "population.toml"
    argv = ["--participants", "2", "--seeds", "0,1", "--workers", "2", "--maxfev", "1"]
    assert main(["calibrate", "--out", str(out), *argv]) == 0
    assert pool_births.made == [(before, pool_births.forked_if_alone(before))]
    assert "evaluations" in capsys.readouterr().out  # the bar was drawn
    assert pool_births.threads_after() == before  # the bar's thread stopped
    assert out.exists()


def test_ctrl_c_with_workers_leaves_no_temporary_database_behind(tmp_path: Path) -> None:
    """The pool's processes are ended at once on Ctrl-C, before their own temporary folders
    were removed: each interruption left two study databases in the temporary folder."""
    import os
    import signal
    import subprocess
    import sys
    import time

    temporary = tmp_path / "tmp"
    temporary.mkdir()
    command = [sys.executable, "-m", "shared_autonomy", "calibrate", "--out",
               str(tmp_path / "x.toml"), "--participants", "8", "--seeds", "0,1",
               "--maxfev", "30", "--workers", "2", "--quiet"]  # fmt: skip
    process = subprocess.Popen(
        command,
        env={**os.environ, "TMPDIR": str(temporary)},
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    assert process.stdout is not None
    assert process.stdout.readline().startswith("calibrating")
    deadline = time.monotonic() + 60  # until a worker's study database exists
    while not list(temporary.rglob("study.sqlite*")) and time.monotonic() < deadline:
        time.sleep(0.02)
    process.send_signal(signal.SIGINT)
    assert process.wait(60) == 130
    assert list(temporary.iterdir()) == []
