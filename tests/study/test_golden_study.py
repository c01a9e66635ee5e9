"""A refactor changes nothing a user sees: a small study gives the figures recorded before it.

``tests/data/golden_study/`` was written by ``tests/data/make_golden_study.py`` on main before
the restructure of issue 16 (one room per idea). This test reruns the same study through the
command line, exports it, and compares every episode metric, every update's statistics, every
step and every questionnaire answer, with the settings it was recorded with
(``study.toml``: the population and the KL stop of that time; ``pi0.pt``: the shipped π0 of
that time, before its start prior became the paper's; so a change of the shipped defaults does
not move it). A renamed column is mapped in :data:`RENAMED` (recorded
name → current name); the recorded values are never edited to make the test pass.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import pytest

from shared_autonomy.cli import main

GOLDEN = Path(__file__).parents[1] / "data" / "golden_study"
TABLES = ("episodes", "updates", "steps", "questionnaire")
RENAMED: dict[str, dict[str, str]] = {
    "episodes": {
        "executed": "n_executed",
        "positives": "n_positive",
        "negatives": "n_negative",
        "overrides_count": "n_overrides",
        "direct_actions": "n_direct",
        "shown": "n_shown",
        "overrides": "override_rate",
        "overrides_per_length": "override_rate_per_length",
    },
    "steps": {"satisfaction": "rating"},
}
"""Columns renamed since the recording, per table: recorded name → the export's name today."""
REL = 1e-6
"""Tolerance on floats: the update's losses go through torch, whose last bits may differ
between CPUs; everything else is expected to be bit-identical."""


def _read(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def _same(recorded: str, now: str) -> bool:
    if recorded == now:
        return True
    try:
        a, b = float(recorded), float(now)
    except ValueError:
        return False
    return math.isclose(a, b, rel_tol=REL, abs_tol=REL)


@pytest.fixture(scope="module")
def export(tmp_path_factory: pytest.TempPathFactory) -> Path:
    arguments = json.loads((GOLDEN / "study.json").read_text())["arguments"]
    # the settings it was run with, and its π0 (the shipped one of that time)
    arguments += ["--study", str(GOLDEN / "study.toml"), "--policy", str(GOLDEN / "pi0.pt")]
    tmp = tmp_path_factory.mktemp("golden")
    db = str(tmp / "study.sqlite")
    assert main(["study", *arguments, "--db", db, "--no-analysis", "--quiet"]) == 0
    assert main(["export", db, "--out", str(tmp / "export")]) == 0
    return tmp / "export"


@pytest.mark.parametrize("table", TABLES)
def test_figures_equal_the_recording(export: Path, table: str) -> None:
    recorded = _read(GOLDEN / f"{table}.csv")
    now = _read(export / f"{table}.csv")
    assert len(now) == len(recorded), f"{table}: {len(now)} rows, recorded {len(recorded)}"
    differences = []
    for i, (old, new) in enumerate(zip(recorded, now, strict=True)):
        for column, value in old.items():
            name = RENAMED.get(table, {}).get(column, column)
            assert name in new, f"{table}: column {column!r} (now {name!r}) is missing"
            if not _same(value, new[name]):
                differences.append(f"row {i} {name}: recorded {value!r}, now {new[name]!r}")
    assert not differences, f"{table}: {len(differences)} differences, e.g. " + "; ".join(
        differences[:5]
    )
