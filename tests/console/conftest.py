"""Console fixtures: a tiny study on the ``lab`` layout, served consoles, a headless Chromium."""

from __future__ import annotations

import os
import shutil
from collections.abc import Callable, Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import anyio
import pytest
from console_kit import CHROMIUM, CHROMIUM_ARGS, lab_study

from shared_autonomy.console import Console, build_console
from shared_autonomy.env import WorldTables, get_encoder, load_layout
from shared_autonomy.policy import Policy
from shared_autonomy.study.procedure import ProcedureConfig

# anyio imports its file module lazily, on the first FileResponse: inside a console's server
# thread, while another thread may import too. Under pytest that import goes through the
# assertion rewriter's ast.parse, which is not safe across threads in CPython 3.11
# ("SystemError: AST constructor recursion depth mismatch"): the static file was cut short and
# the page's load hung. Imported here, once, in the main thread.
anyio.open_file  # noqa: B018


@pytest.fixture(scope="session")
def policy_file(tmp_path_factory: pytest.TempPathFactory) -> str:
    tables = WorldTables.of(load_layout("lab"))
    policy = Policy(get_encoder("paper").size(tables), seed=11, layout_name="lab")
    return str(policy.save(tmp_path_factory.mktemp("policy") / "pi0-lab.pt"))


ConsoleFactory = Callable[..., Console]


@pytest.fixture
def make_console(policy_file: str, tmp_path: Path) -> Iterator[ConsoleFactory]:
    """Start consoles on 127.0.0.1, a free port each; all are stopped after the test."""
    started: list[Console] = []

    def make(
        *experiments: str,
        episodes: int = 1,
        participant: str = "H01",
        db: Path | None = None,
        token: str | None = None,
        procedure: ProcedureConfig | None = None,
        report: bool = True,
    ) -> Console:
        target = db or tmp_path / f"study-{len(started)}" / "study.sqlite"
        target.parent.mkdir(parents=True, exist_ok=True)
        config = lab_study(policy_file, experiments or ("EXP-5",), episodes)
        if procedure is not None:
            config = replace(config, procedure=procedure)
        console = build_console(
            config, target, participant, port=0, token=token, write_report=report
        ).start()
        started.append(console)
        return console

    yield make
    for console in started:
        console.stop()


@pytest.fixture(scope="session")
def browser() -> Iterator[Any]:
    """Headless Chromium (Debian's), driven by the Python playwright package."""
    try:
        from playwright.sync_api import sync_playwright
    except ModuleNotFoundError:
        if os.environ.get("CI"):
            pytest.fail("the playwright package is missing: `make test` installs the dev extras")
        pytest.skip("the Python playwright package is not installed")
    if not Path(CHROMIUM).exists() and shutil.which("chromium") is None:
        if os.environ.get("CI"):
            pytest.fail("Chromium is missing: `make test` installs Debian's chromium")
        pytest.skip("Debian's chromium is not installed")
    with sync_playwright() as playwright:
        chromium = playwright.chromium.launch(
            executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS
        )
        yield chromium
        chromium.close()


@pytest.fixture
def new_page(browser: Any) -> Iterator[Callable[[], Any]]:
    """Fresh pages, each in its own context (its own tab storage); JS errors fail the test."""
    contexts: list[Any] = []
    errors: list[str] = []

    def make() -> Any:
        context = browser.new_context(viewport={"width": 1400, "height": 900})
        contexts.append(context)
        page = context.new_page()
        page.on("pageerror", lambda error: errors.append(str(error)))
        page.set_default_timeout(20_000)
        return page

    yield make
    for context in contexts:
        context.close()
    assert errors == [], f"JavaScript errors on the page: {errors}"
