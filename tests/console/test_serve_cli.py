"""``shared-autonomy serve``: binds loopback, prints the URL with its token, stops on Ctrl-C."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx

from shared_autonomy.cli import main


def write_study(path: Path, policy_file: str) -> Path:
    path.write_text(
        "[study]\n"
        'name = "console-cli"\n'
        'layout = "lab"\n'
        f'policy = "{policy_file}"\n'
        'experiments = ["EXP-1", "EXP-5"]\n'
        "participants = 1\n"
        "episodes = 1\n",
        encoding="utf-8",
    )
    return path


def test_serve_prints_a_tokened_loopback_url_and_serves_until_interrupted(
    policy_file: str, tmp_path: Path
) -> None:
    study = write_study(tmp_path / "study.toml", policy_file)
    db = tmp_path / "console.sqlite"
    command = [
        sys.executable, "-m", "shared_autonomy", "serve", "--study", str(study),
        "--experiment", "EXP-5", "--participant", "H09", "--port", "0", "--db", str(db),
    ]  # fmt: skip
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        lines = []
        assert process.stdout is not None
        for line in process.stdout:
            lines.append(line.rstrip())
            if line.startswith("open: "):
                break
        assert lines[0] == "participant 'H09': EXP-5 × 1 episodes, layout 'lab'", lines
        report = tmp_path / "console-report"  # the report folder of this database only
        assert f"report: {report} (written when the participant has finished)" in lines
        url = lines[-1].removeprefix("open: ")
        assert url.startswith("http://127.0.0.1:") and "/?token=" in url
        dashboard = lines[-2].removeprefix("experimenter's dashboard: ")
        assert dashboard.startswith(url.split("?")[0] + "experimenter?token=")
        assert dashboard.split("=", 1)[1] != url.split("=", 1)[1]  # a token of its own
        blind = httpx.get(url.replace("/?token=", "/api/state?token="), timeout=10).json()
        assert blind["participant"] == "H09" and "experiment" not in blind
        api = dashboard.replace("/experimenter?token=", "/api/experimenter/state?token=")
        state = httpx.get(api, timeout=10).json()
        assert httpx.get(url.split("?")[0] + "api/state", timeout=10).status_code == 401
        for _ in range(500):  # --experiment EXP-5 overrides the file's two experiments
            if state["progress"] is not None:
                break
            time.sleep(0.02)
            state = httpx.get(api, timeout=10).json()
        assert state["progress"]["experiment"] == "EXP-5" and state["progress"]["total"] == 1
    finally:
        process.send_signal(signal.SIGINT)
        code = process.wait(30)
    assert code == 0, process.stderr.read() if process.stderr else ""


def test_serve_refuses_bad_settings_with_exit_code_2(
    policy_file: str, tmp_path: Path, capsys
) -> None:  # type: ignore[no-untyped-def]
    db = str(tmp_path / "x.sqlite")
    assert main(["serve", "--experiment", "EXP-9", "--db", db]) == 2
    assert "experiment 'EXP-9' is unknown; choose one of: EXP-1" in capsys.readouterr().err
    assert main(["serve", "--policy", str(tmp_path / "none.pt"), "--db", db]) == 2
    assert "--policy" in capsys.readouterr().err
    study = write_study(tmp_path / "study.toml", policy_file)
    assert main(["serve", "--study", str(study), "--participant", " ", "--db", db]) == 2
    assert "--participant ' ' is empty" in capsys.readouterr().err
    fresh = tmp_path / "fresh.sqlite"
    assert main(["serve", "--study", str(study), "--token", "short", "--db", str(fresh)]) == 2
    assert "--token is 5 characters: give at least 16" in capsys.readouterr().err
    assert not fresh.exists()


def test_serve_help_names_every_option(capsys) -> None:  # type: ignore[no-untyped-def]
    try:
        main(["serve", "--help"])
    except SystemExit as stop:
        assert stop.code == 0
    text = capsys.readouterr().out
    for flag in ("--host", "--port", "--db", "--study", "--experiment", "--participant"):
        assert flag in text
    assert "--policy" in text and "--layout" in text and "127.0.0.1" in text
