"""The spawned worker pool: tasks run, nothing starts after a shutdown, terminate ends them."""

from __future__ import annotations

import os
import shlex
import time
from concurrent.futures import CancelledError
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path

from shared_autonomy.spawn import SpawnPool


def test_tasks_run_in_other_processes() -> None:
    with SpawnPool(2) as pool:
        pids = {pool.submit(os.getpid).result() for _ in range(4)}
    assert os.getpid() not in pids


def test_at_a_shutdown_the_task_running_ends_and_none_queued_starts(tmp_path: Path) -> None:
    pool = SpawnPool(1)
    started = tmp_path / "started"
    first = pool.submit(os.system, f"touch {shlex.quote(str(started))} && sleep 1")
    second = pool.submit(os.getpid)  # already handed to the worker, or still queued
    while not started.exists():
        time.sleep(0.01)
    pool.shutdown()
    assert first.result() == 0
    assert second.cancelled() or isinstance(second.exception(), CancelledError)


def test_terminate_ends_a_running_task_and_the_pool_shuts_down() -> None:
    pool = SpawnPool(1)
    assert pool.submit(os.getpid).result() != os.getpid()  # the worker is up
    long = pool.submit(time.sleep, 600)
    while not long.running():
        time.sleep(0.01)
    pool.terminate()
    pool.shutdown()
    assert isinstance(long.exception(), BrokenProcessPool)


def test_terminate_after_a_shutdown_does_nothing() -> None:
    pool = SpawnPool(1)
    assert pool.submit(os.getpid).result() != os.getpid()
    pool.shutdown()
    pool.terminate()  # e.g. a run here failed after the spawned processes had finished
