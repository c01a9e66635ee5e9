"""A console restarted with the same tokens (``serve --keep-token``): the open page and the
dashboard reconnect and show the new console's prompt (they kept the stopped one's last
version, above every version of the new process, and dropped each of its states)."""

from __future__ import annotations

import socket
from collections.abc import Callable
from pathlib import Path
from typing import Any

from console_kit import lab_study, open_console, page_state, press

from shared_autonomy.console import Console, build_console
from shared_autonomy.console.launch import stored_token


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_the_open_page_and_dashboard_follow_a_restarted_console(
    policy_file: str, tmp_path: Path, new_page: Callable[[], Any]
) -> None:
    db, port = tmp_path / "study.sqlite", _free_port()

    def start() -> Console:
        return build_console(
            lab_study(policy_file, ("EXP-5",), episodes=3), db, "H01", port=port,
            token=stored_token(db), experimenter_token=stored_token(db, "experimenter"),
            write_report=False,
        ).start()  # fmt: skip

    console = start()
    page, dashboard = new_page(), new_page()
    try:
        state = open_console(page, console)
        dashboard.goto(console.settings.experimenter_url)
        dashboard.wait_for_function("() => window.saDashboard && window.saDashboard.state")
        for _ in range(6):  # the old process's versions climb well above the new one's first
            state = press(page, "Continue", "Space") if state["prompt"] else state
        old_boot = state["boot"]
    finally:
        console.stop()
    page.wait_for_function("() => window.saConsole.state.phase === 'closed'")
    console = start()
    try:
        page.wait_for_function(
            """old => {
                const s = window.saConsole.state;
                return s.boot !== old && s.prompt !== null && s.phase === 'prompt';
            }""",
            arg=old_boot,
            timeout=30_000,
        )
        dashboard.wait_for_function(
            "old => window.saDashboard.state.boot !== old && window.saDashboard.state.prompt",
            arg=old_boot,
            timeout=30_000,
        )
        before = page_state(page)["prompt"]["id"]
        after = press(page, "Continue", "Space")  # and it answers again
        assert after["prompt"] is None or after["prompt"]["id"] != before
    finally:
        console.stop()
