"""``shared-autonomy analyze`` in a subprocess, as a researcher runs it."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

STUDY = Path(__file__).resolve().parents[1] / "data" / "synthetic_study"


def cli(*args: str | Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "MPLBACKEND": "Agg"}
    return subprocess.run(
        [sys.executable, "-m", "shared_autonomy", "analyze", *map(str, args)],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
        check=False,
    )


def test_analyze_a_csv(tmp_path: Path) -> None:
    out = tmp_path / "report"
    result = cli(
        STUDY / "episodes.csv", "--out", out, "--lh-steps", "1,9",
        "--questionnaire", STUDY / "questionnaire.csv", "--pairs", "all",
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    report = (out / "report.html").resolve()
    assert result.stdout.strip().splitlines()[-1] == f"report: {report}"
    assert "H1a: " in result.stdout and "Figure 9 skipped" in result.stdout
    stats = json.loads((out / "stats.json").read_text())
    assert stats["settings"]["pairs"] == "all" and stats["settings"]["lh_steps"] == [1, 9]
    assert len(stats["results"]["1"]["satisfaction"]["posthoc"]) == 10
    assert stats["likert"] is not None


def test_bad_input_exits_2_with_the_fix(tmp_path: Path) -> None:
    result = cli(tmp_path / "missing.csv", "--out", tmp_path / "out")
    assert result.returncode == 2
    assert "does not exist" in result.stderr and "CSV of episode metrics" in result.stderr


def test_database_input_without_store_exits_2(tmp_path: Path) -> None:
    database = tmp_path / "study.sqlite"
    database.write_bytes(b"")
    code = (
        "import sys, types; sys.modules['shared_autonomy.store'] = types.ModuleType('store'); "
        "from shared_autonomy.cli import main; "
        f"sys.exit(main(['analyze', {str(database)!r}, '--out', {str(tmp_path)!r}]))"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=False, timeout=120
    )
    assert result.returncode == 2
    assert "shared_autonomy.store.read_study_frames" in result.stderr


def test_bad_lh_steps_are_refused(tmp_path: Path) -> None:
    result = cli(STUDY, "--out", tmp_path, "--lh-steps", "one")
    assert result.returncode == 2 and "--lh-steps" in result.stderr
    result = cli(STUDY, "--out", tmp_path, "--lh-steps", "1,1")
    assert result.returncode == 2 and "--lh-steps '1,1' names an LH step twice" in result.stderr
    assert not any(tmp_path.iterdir())  # nothing written
