"""The power analysis: intervals and analytic power against reference software, and a small
simulated power analysis run, resumed and extended."""

from __future__ import annotations

import csv
import json
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from sqlalchemy import func, select
from statsmodels.stats.proportion import proportion_confint

from shared_autonomy import __version__, json_values
from shared_autonomy.analysis.anova import rm_anova
from shared_autonomy.env import WorldTables, get_encoder, load_layout
from shared_autonomy.errors import ConfigError, DependencyNotInstalled
from shared_autonomy.policy import Policy
from shared_autonomy.power import (
    Effect,
    PowerConfig,
    ReplicateSpec,
    analytic_power,
    clopper_pearson,
    effect_of,
    run_power,
    summarise,
    write_power_files,
)
from shared_autonomy.power.replicate import read_record
from shared_autonomy.store.database import StudyStore
from shared_autonomy.store.schema import Step
from shared_autonomy.study import StudyConfig, run_study


@pytest.mark.parametrize(("k", "n"), [(0, 20), (1, 20), (7, 20), (19, 20), (20, 20), (3, 7)])
def test_clopper_pearson_is_statsmodels_beta_interval(k: int, n: int) -> None:
    low, high = proportion_confint(k, n, alpha=0.05, method="beta")
    assert clopper_pearson(k, n) == pytest.approx((low, high), abs=1e-12)


def test_analytic_power_is_pingouins_worked_example() -> None:
    # pingouin.power_rm_anova's documentation: eta² 0.1, m = 3, n = 20, corr 0.5 → 0.8913.
    assert analytic_power(Effect(0.1, 0.5, 20), m=3, n=20, alpha=0.05) == pytest.approx(
        0.8913, abs=5e-5
    )


def _compound_symmetry(
    rng: np.random.Generator, n: int, means: np.ndarray, sd: float, rho: float
) -> np.ndarray:
    """Participants × conditions: a shared participant effect plus independent noise."""
    person = rng.normal(0.0, sd * np.sqrt(rho), size=(n, 1))
    noise = rng.normal(0.0, sd * np.sqrt(1.0 - rho), size=(n, means.size))
    return means + person + noise


def test_effect_of_recovers_a_known_population() -> None:
    means, sd, rho = np.array([0.0, 0.2, 0.4, 0.1]), 1.0, 0.6
    f_squared = np.mean((means - means.mean()) ** 2) / sd**2
    effect = effect_of(_compound_symmetry(np.random.default_rng(0), 40_000, means, sd, rho))
    assert effect is not None
    assert effect.eta_squared == pytest.approx(f_squared / (1 + f_squared), rel=0.03)
    assert effect.corr == pytest.approx(rho, abs=0.01)


def test_analytic_power_matches_the_rejection_rate_of_our_rm_anova() -> None:
    """Under compound symmetry and normal errors the analytic power is the Monte Carlo one."""
    rng = np.random.default_rng(1)
    means, sd, rho, n, draws = np.array([0.0, 0.6, 0.3]), 1.0, 0.5, 12, 400
    columns = ["A", "B", "C"]
    rejected = 0
    for _ in range(draws):
        wide = pd.DataFrame(_compound_symmetry(rng, n, means, sd, rho), columns=columns)
        rejected += rm_anova(wide).p < 0.05
    f_squared = np.mean((means - means.mean()) ** 2) / sd**2
    effect = Effect(f_squared / (1 + f_squared), rho, n)
    expected = analytic_power(effect, m=3, n=n, alpha=0.05)
    assert 0.2 < expected < 0.8  # a case where power is neither trivial nor saturated
    assert rejected / draws == pytest.approx(expected, abs=3 * np.sqrt(0.25 / draws))


@pytest.mark.parametrize(
    ("values", "message"),
    [
        ({"participants": (1, 10)}, "--participants 1 is below 2"),
        ({"participants": (10, 10)}, "lists a count twice"),
        ({"replicates": 0}, "--replicates 0 must be a whole number >= 1"),
        ({"hypotheses": ("H4",)}, "names H4"),
        ({"steps": "some"}, "--steps 'some' must be one of all, none"),
        (
            {"hypotheses": ("H1b",), "study": StudyConfig(episodes=2)},
            "H1b compares the last LH step with the first, and --episodes 2 has one",
        ),
        (  # named beside a hypothesis it can judge: refused too, not dropped unsaid
            {"hypotheses": ("H1a", "H1b"), "study": StudyConfig(episodes=2)},
            "H1b compares the last LH step with the first, .* or leave H1b out",
        ),
    ],
)
def test_bad_settings_name_the_field(values: dict[str, object], message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        PowerConfig(**values)  # type: ignore[arg-type]


def test_the_default_hypotheses_are_those_the_protocol_can_judge() -> None:
    assert PowerConfig().hypotheses == ("H1a", "H1b", "H2")
    assert PowerConfig(StudyConfig(episodes=2)).hypotheses == ("H1a", "H2")
    assert PowerConfig(hypotheses=("H2", "H1a")).hypotheses == ("H2", "H1a")


TINY = StudyConfig(experiments=("EXP-1", "EXP-5"), episodes=2)


@pytest.fixture(scope="module")
def first_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, PowerConfig, str]:
    out = tmp_path_factory.mktemp("power")
    config = PowerConfig(TINY, participants=(3, 2), replicates=2, steps="none", keep_databases=True)
    outcome = run_power(config, out)
    assert outcome.ran == 2
    return out, config, (out / "power.json").read_text()


def test_power_files_hold_every_test_per_count(first_run: tuple[Path, PowerConfig, str]) -> None:
    out, _, text = first_run
    power = json.loads(text)
    assert [s["participants"] for s in power["settings"]] == [2, 3]  # sorted
    records = [read_record(out / "replicates" / f"r00{i}.json") for i in (1, 2)]
    assert all(r is not None for r in records)
    for setting in power["settings"]:
        n = str(setting["participants"])
        assert {"H1a", "H2", "anova/satisfaction/lh1"} <= set(setting["power"])
        # Two episodes leave one LH step, where H1b (last against first) cannot be judged:
        # it is left out, not reported at power 0.
        assert "H1b" not in setting["power"]
        for test, share in setting["power"].items():
            hits = sum(r["significant"][n][test] for r in records if r is not None)
            assert share == hits / 2
            assert setting["ci"][test] == pytest.approx(list(clopper_pearson(hits, 2)))
        assert set(setting["analytic"]) <= set(setting["power"])
    csv = pd.read_csv(out / "power.csv")
    assert len(csv) == 2 * len(power["settings"][0]["power"])
    assert (out / "power.png").stat().st_size > 10_000
    # Every JSON file is standard JSON (the settings' target_kl = inf was a bare Infinity).
    for path in [*out.glob("*.json"), *(out / "replicates").glob("*.json")]:
        json.loads(path.read_text(encoding="utf-8"), parse_constant=_refuse_token)


def _refuse_token(token: str) -> None:
    raise AssertionError(f"{token} is not standard JSON")


def test_a_replicates_first_participants_are_the_smaller_study(
    first_run: tuple[Path, PowerConfig, str], tmp_path: Path
) -> None:
    """Common random numbers: the test at n = 2 is the study of 2 participants, same seed."""
    out, config, _ = first_run
    spec = ReplicateSpec(config, 0, str(out / "replicates"))
    small = spec.study().with_overrides(participants=2)
    run_study(small, tmp_path / "small.sqlite", steps="none")

    def metrics(db: str | Path) -> pd.DataFrame:
        from shared_autonomy.store import read_study_frames

        episodes = read_study_frames(db, steps=False)["episodes"]
        kept = episodes[episodes["participant"].isin(["P01", "P02"])]
        columns = ["participant", "experiment", "lh_step", "satisfaction", "task_return"]
        return kept[columns].reset_index(drop=True)

    pd.testing.assert_frame_equal(metrics(spec.db), metrics(tmp_path / "small.sqlite"))
    store = StudyStore(spec.db)
    try:
        with store.session() as session:  # --steps none: no per-step rows at all
            assert session.execute(select(func.count()).select_from(Step)).scalar_one() == 0
    finally:
        store.close()


def test_rerun_continues_and_extends(first_run: tuple[Path, PowerConfig, str]) -> None:
    out, config, text = first_run
    table = (out / "power.csv").read_text()
    # A folder an earlier version wrote, with Python's bare Infinity and without the policy's
    # hash and the package version, continues as well (and keeps both from then on).
    settings = out / "power_settings.json"
    written = json_values.loads(settings.read_text())
    sha = written["study"].pop("policy_sha256")
    assert written.pop("version") == __version__
    settings.write_text(json.dumps(written), encoding="utf-8")
    assert "Infinity" in settings.read_text()
    again = run_power(config, out)
    assert again.ran == 0 and (out / "power.json").read_text() == text
    # Read back, the records' tests came in their JSON's sorted order, and so did the CSV's
    # rows: the same seed gave another file.
    assert (out / "power.csv").read_text() == table
    kept = json_values.loads(settings.read_text())
    assert kept["study"]["policy_sha256"] == sha and kept["version"] == __version__
    # An interrupted replicate: its record lost, its database kept. It resumes, and one more
    # replicate is added; the resumed replicate's record is what it was.
    record = out / "replicates" / "r002.json"
    before = json.loads(record.read_text())
    record.unlink()
    more = run_power(PowerConfig(TINY, participants=(2, 3), replicates=3, steps="none"), out)
    assert more.ran == 2
    resumed = json.loads(record.read_text())
    assert resumed.pop("database_kept") is False and before.pop("database_kept") is True
    assert resumed == before
    # Without keep_databases a replicate's database goes once its record is written.
    folder = out / "replicates"
    assert (folder / "r001.sqlite").exists()  # read back, not rerun: kept, as it asked
    assert not (folder / "r002.sqlite").exists() and not (folder / "r003.sqlite").exists()
    assert json.loads((out / "power.json").read_text())["replicates"] == 3
    # Stopped between a record and its database's removal, the database stayed for good;
    # a rerun now removes it (only where the record says it was not to be kept).
    (folder / "r003.sqlite").write_bytes(b"left behind")
    assert (
        run_power(PowerConfig(TINY, participants=(2, 3), replicates=3, steps="none"), out).ran == 0
    )
    assert not (folder / "r003.sqlite").exists() and (folder / "r001.sqlite").exists()


def test_ray_workers_in_another_folder_write_where_the_driver_reads(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """On a cluster a Ray task runs in its raylet's folder: a relative --out put the records
    there, and the driver's folder held none (a rerun ran everything again)."""
    pytest.importorskip("ray")
    import ray

    driver, worker = tmp_path / "driver", tmp_path / "worker"
    driver.mkdir(), worker.mkdir()
    monkeypatch.chdir(driver)
    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False)
    try:
        chdir = ray.remote(lambda: __import__("os").chdir(str(worker)))
        ray.get(chdir.remote())  # the one worker process now runs in another folder
        config = PowerConfig(TINY, participants=(2,), replicates=1, steps="none")
        assert run_power(config, "rel", backend="ray").ran == 1
    finally:
        ray.shutdown()
    assert read_record(driver / "rel" / "replicates" / "r001.json") is not None
    assert not (worker / "rel").exists()
    assert run_power(config, driver / "rel").ran == 0  # the rerun finds it


def test_ray_missing_is_refused_before_anything_is_written(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """It left power_settings.json and replicates/, and the folder then refused other
    settings of a run that never ran."""
    monkeypatch.setitem(sys.modules, "ray", None)
    config = PowerConfig(TINY, participants=(2,), replicates=1, steps="none")
    with pytest.raises(DependencyNotInstalled, match="Ray"):
        run_power(config, tmp_path / "out", backend="ray")
    assert not (tmp_path / "out").exists()


def test_other_settings_in_the_same_folder_are_refused(
    first_run: tuple[Path, PowerConfig, str],
) -> None:
    out, _, _ = first_run
    other = PowerConfig(
        TINY.with_overrides(seed=5), participants=(2, 3), replicates=2, steps="none"
    )
    with pytest.raises(ConfigError, match=r"other settings \(they differ in: study\.seed\)"):
        run_power(other, out)


def test_a_policy_file_replaced_between_runs_is_refused(tmp_path: Path) -> None:
    """The folder keeps the policy's weights hash, not only its file's name (two policies'
    replicates were pooled under one name)."""
    tables = WorldTables.of(load_layout("paper"))
    path = Policy(get_encoder("paper").size(tables), seed=7).save(tmp_path / "pi0.pt")
    config = PowerConfig(
        TINY.with_overrides(policy=str(path), episodes=2), participants=(2,), replicates=1,
        steps="none",
    )  # fmt: skip
    assert run_power(config, tmp_path / "power").ran == 1
    Policy(get_encoder("paper").size(tables), seed=8).save(path)  # other weights, same name
    more = PowerConfig(config.study, participants=(2,), replicates=2, steps="none")
    with pytest.raises(ConfigError, match=r"differ in: study\.policy_sha256"):
        run_power(more, tmp_path / "power")


def test_another_versions_folder_is_refused_unchanged(tmp_path: Path) -> None:
    """Replicates of two versions of the package are never pooled into one figure."""
    config = PowerConfig(TINY, participants=(2,), replicates=1, steps="none")
    assert run_power(config, tmp_path).ran == 1
    settings = tmp_path / "power_settings.json"
    written = json_values.loads(settings.read_text())
    settings.write_text(json_values.dumps({**written, "version": "0.0.1"}), encoding="utf-8")
    before = {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}
    more = PowerConfig(TINY, participants=(2,), replicates=2, steps="none")
    with pytest.raises(ConfigError, match=r"run by shared-autonomy 0\.0\.1, and this is"):
        run_power(more, tmp_path)
    assert {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()} == before


def test_an_interrupted_csv_leaves_the_last_one_whole(
    first_run: tuple[Path, PowerConfig, str], monkeypatch: pytest.MonkeyPatch
) -> None:
    out, config, _ = first_run
    before = (out / "power.csv").read_bytes()

    def killed(*_: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(csv.DictWriter, "writerows", killed)
    result = summarise(config, [read_record(out / "replicates" / "r001.json")] * 2)
    with pytest.raises(KeyboardInterrupt):
        write_power_files(result, out)
    assert (out / "power.csv").read_bytes() == before
    assert not [p.name for p in out.iterdir() if p.name.endswith(".partial")]


@pytest.mark.parametrize("backend", ["process", "ray"])
def test_parallel_engines_give_the_serial_figures(
    first_run: tuple[Path, PowerConfig, str], backend: str, tmp_path: Path
) -> None:
    if backend == "ray":
        pytest.importorskip("ray")
    _, config, text = first_run
    outcome = run_power(config, tmp_path / backend, workers=2, backend=backend)
    assert outcome.ran == 2
    assert (tmp_path / backend / "power.json").read_text() == text


def test_an_interrupted_power_run_keeps_its_finished_replicates(tmp_path: Path) -> None:
    """Ctrl-C mid-way: a message, exit 130, no traceback; rerunning reads the finished back.

    The run is paused (SIGSTOP) as soon as its first record exists, so the signal lands
    mid-run whatever the machine's speed (it used to be skipped when the run finished first)."""
    out = tmp_path / "power"
    replicates = 6
    command = [
        sys.executable, "-m", "shared_autonomy", "power", "--participants", "2,3",
        "--replicates", str(replicates), "--experiments", "1,5", "--episodes", "2", "--steps",
        "none", "--quiet", "--out", str(out),
    ]  # fmt: skip
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 300
    while not (out / "replicates" / "r001.json").exists():
        assert time.monotonic() < deadline and process.poll() is None, "no replicate in 300 s"
        time.sleep(0.005)
    process.send_signal(signal.SIGSTOP)  # mid-run: five replicates of seconds each to go
    process.send_signal(signal.SIGINT)
    process.send_signal(signal.SIGCONT)
    stdout, stderr = process.communicate(timeout=120)
    assert process.returncode == 130, stderr
    assert "rerun the same command to continue" in stdout and "Traceback" not in stderr
    finished = {p.name for p in (out / "replicates").glob("r*.json")}
    assert "r001.json" in finished and len(finished) < replicates
    again = subprocess.run(command, capture_output=True, text=True, timeout=600, check=True)
    ran = replicates - len(finished)
    assert f"{ran} replicates run, {len(finished)} read back" in again.stdout


def test_the_workers_fork_though_the_progress_bar_is_drawn(
    tmp_path: Path, pool_births: Any, capsys: pytest.CaptureFixture[str]
) -> None:
    """The bar (rich, redrawn from a thread of its own) starts once the pool is up, so on
    Linux its workers fork rather than spawn."""
    import threading

    from shared_autonomy.cli import main
    from shared_autonomy.power import run as power_run

    before = threading.active_count()
    pool_births.watch(power_run)
    out = tmp_path / "power"
    argv = ["--participants", "2,3", "--replicates", "2", "--experiments", "1,5"]
    argv += ["--episodes", "2", "--steps", "none", "--workers", "2", "--out", str(out)]
    assert main(["power", *argv]) == 0
    assert pool_births.made == [(before, pool_births.forked_if_alone(before))]
    printed = capsys.readouterr().out
    assert "replicates" in printed and "2/2" in printed  # the bar was drawn, to its end
    assert pool_births.threads_after() == before  # and its thread stopped
