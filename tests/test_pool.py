"""The worker pool, forked or spawned: tasks run, nothing starts after a shutdown, terminate
ends them; fork where it is safe."""

from __future__ import annotations

import os
import shlex
import sys
import threading
import time
from concurrent.futures import CancelledError
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path

import pytest

from shared_autonomy.errors import ConfigError
from shared_autonomy.pool import START_METHOD_VARIABLE, WorkerPool, start_method

_HERE = {"set": False}
"""Set in this process; a forked worker, a copy of it, sees it set; a spawned one does not."""


@pytest.fixture(params=["fork", "spawn"])
def method(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> str:
    """The test with each start method (those of the choice itself set the variable their
    own way, and run once)."""
    method = str(request.param)
    if method == "fork" and sys.platform != "linux":
        pytest.skip("workers fork on Linux only")
    monkeypatch.setenv(START_METHOD_VARIABLE, method)
    return method


def _is_set() -> bool:
    return _HERE["set"]


def test_a_forked_worker_is_a_copy_of_this_process_and_a_spawned_one_is_new(
    method: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(_HERE, "set", True)
    with WorkerPool(1) as pool:
        assert pool.start_method == method
        assert pool.submit(_is_set).result() == (method == "fork")


def test_without_the_variable_workers_fork_on_linux_unless_another_thread_runs(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.delenv(START_METHOD_VARIABLE, raising=False)
    expected = "fork" if sys.platform == "linux" and threading.active_count() == 1 else "spawn"
    assert start_method() == expected
    release = threading.Event()
    other = threading.Thread(target=release.wait)
    other.start()
    try:
        assert start_method() == "spawn"  # a fork could copy a lock the other thread holds
    finally:
        release.set()
        other.join()


def test_a_bad_start_method_names_the_variable_and_the_choices(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setenv(START_METHOD_VARIABLE, "Fork")
    with pytest.raises(ConfigError, match=r"SHARED_AUTONOMY_START_METHOD='Fork' must be 'fork' or"):
        WorkerPool(1)


@pytest.mark.usefixtures("method")
def test_tasks_run_in_other_processes() -> None:
    with WorkerPool(2) as pool:
        pids = {pool.submit(os.getpid).result() for _ in range(4)}
    assert os.getpid() not in pids


@pytest.mark.usefixtures("method")
def test_at_a_shutdown_the_task_running_ends_and_none_queued_starts(tmp_path: Path) -> None:
    pool = WorkerPool(1)
    started = tmp_path / "started"
    first = pool.submit(os.system, f"touch {shlex.quote(str(started))} && sleep 1")
    second = pool.submit(os.getpid)  # already handed to the worker, or still queued
    deadline = time.monotonic() + 120
    while not started.exists():
        assert time.monotonic() < deadline, "the first task did not start in 120 s"
        time.sleep(0.01)
    pool.shutdown()
    assert first.result() == 0
    assert second.cancelled() or isinstance(second.exception(), CancelledError)


@pytest.mark.usefixtures("method")
def test_terminate_ends_a_running_task_and_the_pool_shuts_down() -> None:
    pool = WorkerPool(1)
    assert pool.submit(os.getpid).result() != os.getpid()  # the worker is up
    long = pool.submit(time.sleep, 600)
    deadline = time.monotonic() + 120
    while not long.running():
        assert time.monotonic() < deadline, "the long task did not start in 120 s"
        time.sleep(0.01)
    pool.terminate()
    pool.shutdown()
    assert isinstance(long.exception(), BrokenProcessPool)


@pytest.mark.usefixtures("method")
def test_terminate_after_a_shutdown_does_nothing() -> None:
    pool = WorkerPool(1)
    assert pool.submit(os.getpid).result() != os.getpid()
    pool.shutdown()
    pool.terminate()  # e.g. a run here failed after the worker processes had finished


KILLED_PARENT = """
import os, sys, time
from shared_autonomy.pool import WorkerPool

if __name__ == "__main__":
    pool = WorkerPool(1)
    pool.submit(os.getpid).result()
    pid = pool.submit(os.getpid).result()
    print(pid, flush=True)
    pool.submit(time.sleep, 600)  # a long task under way when the parent is killed
    time.sleep(600)
"""


def test_a_worker_ends_when_its_parent_is_killed(method: str, tmp_path: Path) -> None:
    """A killed `study --workers 2` left its worker running (writing its run, then waiting
    for tasks for good), beside the rerun that played the same run."""
    import signal
    import subprocess

    script = tmp_path / "parent.py"
    script.write_text(KILLED_PARENT)
    parent = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    try:
        assert parent.stdout is not None
        worker = int(parent.stdout.readline())
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait(10)
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            try:
                os.kill(worker, 0)
            except ProcessLookupError:
                break
            time.sleep(0.1)
        else:
            os.kill(worker, signal.SIGKILL)
            pytest.fail(f"worker {worker} outlived its killed parent by 20 s")
    finally:
        parent.kill()
