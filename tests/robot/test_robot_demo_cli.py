"""`shared-autonomy robot-demo`: one episode on the arm, frames, GIF and the per-move table."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from shared_autonomy.cli import main

pytest.importorskip("mujoco")
pytest.importorskip("ruckig")
pytest.importorskip("dm_control")


def test_robot_demo_plays_the_scripted_episode(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "demo"
    code = main(
        ["robot-demo", "--scripted", "--out", str(out), "--size", "96x72", "--frame-period", "3"]
    )
    printed = capsys.readouterr().out
    assert code == 0
    assert "autonomy: scripted nearest-goal autonomy" in printed
    assert "success in 26 actions" in printed
    assert "objects at storage (measured in MuJoCo): 3/3" in printed
    with (out / "moves.csv").open(encoding="utf-8") as handle:
        rows = list(csv.DictReader(handle))
    # home, 26 moves, 3 grabs, 3 releases
    assert [r["call"] for r in rows].count("move") == 26
    assert len(rows) == 33 and rows[0]["call"] == "home"
    assert all(r["reached"] == "1" and float(r["error_mm"]) <= 5.0 for r in rows)
    assert sorted(p.name for p in out.glob("frame_*.png"))[-1] == "frame_033.png"
    from PIL import GifImagePlugin, Image

    with Image.open(out / "episode.gif") as gif:
        assert isinstance(gif, GifImagePlugin.GifImageFile)
        assert gif.size == (96, 72) and gif.n_frames > 10


def test_robot_demo_with_a_policy_checkpoint(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    policy_module = pytest.importorskip("shared_autonomy.policy")
    from shared_autonomy.env import WorldTables, get_encoder, load_layout

    size = get_encoder("paper").size(WorldTables.of(load_layout("paper")))
    checkpoint = policy_module.Policy(size, seed=0).save(tmp_path / "pi0.pt")
    out = tmp_path / "demo"
    code = main(
        [
            "robot-demo",
            "--out",
            str(out),
            "--policy",
            str(checkpoint),
            "--max-steps",
            "3",
            "--size",
            "64x48",
            "--frame-period",
            "0",
        ]
    )
    printed = capsys.readouterr().out
    assert code == 0
    assert f"autonomy: policy {str(checkpoint)!r}" in printed
    assert "truncated in 3 actions" in printed or "success" in printed
    assert not (out / "episode.gif").exists()


def test_robot_demo_rejects_a_bad_size(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["robot-demo", "--out", str(tmp_path), "--size", "big"]) == 2
    assert "--size 'big' must look like 480x360" in capsys.readouterr().err


def test_robot_demo_plays_the_shipped_base_policy_by_default(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "demo"
    code = main(["robot-demo", "--out", str(out), "--size", "64x48", "--frame-period", "0"])
    printed = capsys.readouterr().out
    assert code == 0
    assert "autonomy: the shipped base policy of 'paper'" in printed
    assert "objects at storage (measured in MuJoCo): 3/3" in printed
