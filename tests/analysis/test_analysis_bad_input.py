"""Bad analysis input ends in a message naming it (exit 2), never a traceback."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from shared_autonomy.cli import main


def _episodes(**column: object) -> pd.DataFrame:
    rows = [
        {"participant": p, "experiment": e, "lh_step": step, "satisfaction": 0.4 + 0.1 * k,
         "override_rate": 0.05, "task_return": 1.0 + k, "episode_length": 30 - k}
        for k, p in enumerate(("P1", "P2", "P3"))
        for e in ("EXP-1", "EXP-5")
        for step in (1, 9)
    ]  # fmt: skip
    frame = pd.DataFrame(rows)
    for name, value in column.items():
        frame[name] = value
    return frame


@pytest.mark.parametrize(
    ("column", "message"),
    [
        ({"satisfaction": float("inf")}, "satisfaction = inf in row 0: give a finite number"),
        ({"lh_step": -1}, "lh_step = -1 in row 0: LH steps count from 0"),
    ],
)
def test_non_finite_metrics_and_negative_lh_steps_are_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], column: dict[str, object], message: str
) -> None:
    path = tmp_path / "episodes.csv"
    _episodes(**column).to_csv(path, index=False)
    assert main(["analyze", str(path), "--out", str(tmp_path / "out")]) == 2
    assert message in capsys.readouterr().err


def test_a_metric_without_any_value_is_reported_untestable(tmp_path: Path) -> None:
    path = tmp_path / "episodes.csv"
    _episodes(satisfaction=float("nan")).to_csv(path, index=False)
    assert main(["analyze", str(path), "--out", str(tmp_path / "out")]) == 0
    assert "no values in these cells" in (tmp_path / "out" / "stats.json").read_text()


def test_a_file_that_is_not_a_database_is_named(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    text = tmp_path / "study.sqlite"
    text.write_text("hello")
    assert main(["analyze", str(text), "--out", str(tmp_path / "out")]) == 2
    assert "is not a study database" in capsys.readouterr().err
    assert text.read_text() == "hello"
