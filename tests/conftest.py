"""Shared test settings and services (a real PostgreSQL server, started on 127.0.0.1)."""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from types import ModuleType

import matplotlib
import pytest

matplotlib.use("Agg")
os.environ.setdefault("MPLBACKEND", "Agg")


MISSING_DEPENDENCY = ("could not import", "No module named")
"""How a skip for a missing package reads (``pytest.importorskip``; ROS's import error)."""


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]) -> Iterator[None]:
    """In CI (``CI`` set), a test skipped for a missing package fails instead: ``make test``
    installs every package the tests use (the dev extras, ROS, Chromium, PostgreSQL), so a
    skip there hides a broken install, as the PostgreSQL and Chromium fixtures already say."""
    outcome = yield
    report = outcome.get_result()  # type: ignore[attr-defined]
    if not os.environ.get("CI") or not report.skipped:
        return
    reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else str(report.longrepr)
    if any(mark in reason for mark in MISSING_DEPENDENCY):
        report.outcome = "failed"
        report.longrepr = f"skipped in CI for a missing package (`make test` installs it): {reason}"


@pytest.fixture
def make_unwritable() -> Iterator[Callable[[Path], None]]:
    """Make a file or folder unwritable to this process, until the test ends: its mode without
    write bits, and for root (whom modes do not stop) the immutable attribute as well (the
    test is skipped where the file system has none)."""
    done: list[tuple[Path, int]] = []
    root = os.geteuid() == 0

    def unwritable(path: Path) -> None:
        mode = path.stat().st_mode & 0o7777
        path.chmod(mode & ~0o222)
        done.append((path, mode))
        if root and subprocess.run(["chattr", "+i", str(path)], check=False).returncode != 0:
            pytest.skip("running as root, and this file system has no immutable attribute")

    try:
        yield unwritable
    finally:
        for path, mode in reversed(done):
            if root:
                subprocess.run(["chattr", "-i", str(path)], check=False)
            path.chmod(mode)


def _binary(name: str) -> str | None:
    found = shutil.which(name)
    if found:
        return found
    candidates = sorted(Path("/usr/lib/postgresql").glob(f"*/bin/{name}"))
    return str(candidates[-1]) if candidates else None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture(scope="session")
def postgres_url() -> Iterator[str]:
    initdb, pg_ctl = _binary("initdb"), _binary("pg_ctl")
    if initdb is None or pg_ctl is None:
        if os.environ.get("CI"):
            pytest.fail("PostgreSQL is not installed: `make test` installs Debian's postgresql")
        pytest.skip("PostgreSQL server binaries not found (Debian package postgresql)")
    root = Path(tempfile.mkdtemp(prefix="sa-pg-"))
    data = root / "data"
    as_user: list[str] = []
    if os.geteuid() == 0:  # the server refuses to run as root
        as_user = ["runuser", "-u", "postgres", "--"]
        shutil.chown(root, "postgres")
    port = _free_port()
    subprocess.run(
        [*as_user, initdb, "-D", str(data), "-U", "study", "--auth=trust", "-E", "UTF8"],
        check=True,
        capture_output=True,
    )
    options = f"-h 127.0.0.1 -p {port} -k {root} -F"
    subprocess.run(
        [*as_user, pg_ctl, "-D", str(data), "-o", options, "-l", str(root / "log"), "-w", "start"],
        check=True,
        capture_output=True,
    )
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    break
            time.sleep(0.2)
        yield f"postgresql://study@127.0.0.1:{port}/postgres"
    finally:
        subprocess.run(
            [*as_user, pg_ctl, "-D", str(data), "-m", "fast", "-w", "stop"], capture_output=True
        )
        shutil.rmtree(root, ignore_errors=True)


class PoolBirths:
    """Records, for every :class:`~shared_autonomy.pool.WorkerPool` a watched module makes, the
    Python threads running when it was made and how its workers started. A pool made while
    another thread runs spawns them, on Linux too (see :mod:`shared_autonomy.pool`)."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch) -> None:
        from shared_autonomy.pool import START_METHOD_VARIABLE

        monkeypatch.delenv(START_METHOD_VARIABLE, raising=False)  # the rule decides
        self._monkeypatch = monkeypatch
        self.made: list[tuple[int, str]] = []
        self._threads: set[threading.Thread] = set()

    def watch(self, module: ModuleType) -> None:
        """Record the pools ``module`` makes (through its name ``WorkerPool``)."""
        from shared_autonomy.pool import WorkerPool

        made = self.made
        self._threads = set(threading.enumerate())

        class Recorded(WorkerPool):
            def __init__(self, processes: int) -> None:
                threads = threading.active_count()
                super().__init__(processes)
                made.append((threads, self.start_method))

        self._monkeypatch.setattr(module, "WorkerPool", Recorded)

    def threads_after(self) -> int:
        """The Python threads running once those started since :meth:`watch` have ended,
        each given 10 s (a progress bar's refresh thread is told to stop, not joined, so it
        may still be finishing its last wait)."""
        for thread in set(threading.enumerate()) - self._threads:
            thread.join(timeout=10)
        return threading.active_count()

    @staticmethod
    def forked_if_alone(threads_before: int) -> str:
        """The start method of a pool made with no thread started since ``threads_before``
        were counted: fork on Linux when that was this one alone, else spawn (another test
        may have left a thread, e.g. rospy's, which cannot be stopped)."""
        return "fork" if sys.platform == "linux" and threads_before == 1 else "spawn"


@pytest.fixture
def pool_births(monkeypatch: pytest.MonkeyPatch) -> PoolBirths:
    return PoolBirths(monkeypatch)
