"""The worker processes of the study, power and calibration pools: started at once where
that is safe, and quiet on Ctrl-C.

A worker can start two ways. **Forked** (Linux, when this process runs no other thread), it is
a copy of this process, with torch, the package and the compiled kernels already loaded: up in
a few milliseconds. **Spawned** (elsewhere, or when another thread runs, where a fork could copy
a lock that thread holds and hang), it is a new interpreter that imports all of that first:
some 5 s, much of a short study. ``SHARED_AUTONOMY_START_METHOD`` (``fork`` or ``spawn``)
overrides the choice. A pool forks its workers when it is made, so its caller makes it at a
safe moment: before starting threads, and with no database connection open (SQLite's locks do
not survive a fork; the study's store closes its connections first and reopens them after).

A Ctrl-C at a terminal reaches every process of the foreground job. Left as they are, the
workers would each print a traceback, and a task already handed to a worker would still run
to its end after the Ctrl-C. So the processes of a :class:`WorkerPool` ignore Ctrl-C except
while they run a task, refuse a task that reaches them after the pool was shut down, and are
ended at once when the pool is left on an exception (:meth:`WorkerPool.terminate`).

This module imports only the standard library and the package's exceptions: a spawned
worker reads it to set itself up before it unpickles its first task, whose imports (torch and
most of the package, the bulk of the start-up) then happen with Ctrl-C ignored. Only the first
half-second or so (the interpreter, the package's light top level and, under the command line,
its parser, which imports no torch) comes before.

>>> import operator
>>> with WorkerPool(1) as pool:
...     pool.submit(operator.add, 2, 3).result()
5
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from concurrent.futures import CancelledError, Future, ProcessPoolExecutor
from multiprocessing import get_all_start_methods, get_context
from types import TracebackType
from typing import Any, TypeVar

from shared_autonomy.errors import ConfigError

T = TypeVar("T")

START_METHOD_VARIABLE = "SHARED_AUTONOMY_START_METHOD"
"""The environment variable that overrides :func:`start_method`'s choice."""

_stopped: Any = None
"""In a worker: its pool's stop event (set when the pool is shut down)."""


def start_method() -> str:
    """How a pool made now starts its workers: ``fork`` on Linux while this process runs no
    other thread, else ``spawn``, unless ``SHARED_AUTONOMY_START_METHOD`` says which.

    Bad input names the variable and changes nothing:

    >>> os.environ[START_METHOD_VARIABLE] = "forkserver"
    >>> start_method()  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    shared_autonomy.errors.ConfigError: SHARED_AUTONOMY_START_METHOD='forkserver' must be ...
    >>> del os.environ[START_METHOD_VARIABLE]
    """
    chosen = os.environ.get(START_METHOD_VARIABLE, "")
    if chosen not in ("", "fork", "spawn"):
        raise ConfigError(
            f"{START_METHOD_VARIABLE}={chosen!r} must be 'fork' or 'spawn' (or unset: fork on "
            "Linux when no other thread runs, else spawn)"
        )
    if chosen == "fork" and "fork" not in get_all_start_methods():
        raise ConfigError(f"{START_METHOD_VARIABLE}=fork: this platform cannot fork; use spawn")
    if chosen:
        return chosen
    return "fork" if sys.platform == "linux" and threading.active_count() == 1 else "spawn"


PARENT_CHECK_S = 1.0
"""How often a worker checks that the process that made its pool still runs."""


def _start(stopped: Any, parent: int) -> None:
    global _stopped
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _stopped = stopped
    threading.Thread(target=_end_with, args=(parent,), name="parent-watch", daemon=True).start()


def _end_with(parent: int) -> None:
    """End this worker once its parent is gone (killed, say): left running, it went on
    writing its run, then waited for tasks for good, and a rerun played the same run beside
    it. What it had not committed is rolled back, as for any interrupted run."""
    while os.getppid() == parent:
        time.sleep(PARENT_CHECK_S)
    os._exit(1)


def _call(task: Callable[..., T], *args: Any) -> T:
    if _stopped is not None and _stopped.is_set():
        raise CancelledError("the pool was shut down before this task started")
    signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        return task(*args)
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)


class WorkerPool:
    """``processes`` worker processes running tasks, interruptible by Ctrl-C only while they
    run one (the task's future then holds the ``KeyboardInterrupt``); forked at once, or
    spawned as tasks arrive, as :func:`start_method` decides."""

    def __init__(self, processes: int) -> None:
        self.processes = processes
        self.start_method = start_method()
        context = get_context(self.start_method)
        self._stopped = context.Event()
        self._executor = ProcessPoolExecutor(
            max_workers=processes,
            mp_context=context,
            initializer=_start,
            initargs=(self._stopped, os.getpid()),
        )
        if self.start_method == "fork":
            for stream in (sys.stdout, sys.stderr):  # not written again by each copy
                if stream is not None:
                    stream.flush()
            self._executor.submit(int)  # forks every worker now, from this thread

    def submit(self, task: Callable[..., T], *args: Any) -> Future[T]:
        """``task(*args)`` in a worker (``task`` and ``args`` must pickle)."""
        return self._executor.submit(_call, task, *args)

    def terminate(self) -> None:
        """Stop at once: no task starts from now on, and the worker processes end (a task
        running is cut short; what it stored stays, as after a crash)."""
        self._stopped.set()
        end_all = getattr(self._executor, "terminate_workers", None)  # Python 3.14
        if end_all is not None:
            end_all()
            return
        workers = getattr(self._executor, "_processes", None) or {}  # None once shut down
        for process in list(workers.values()):
            process.terminate()

    def shutdown(self) -> None:
        """Start no more tasks (those queued are cancelled, or refused by the worker they
        already reached) and wait for those running."""
        self._stopped.set()
        self._executor.shutdown(wait=True, cancel_futures=True)

    def __enter__(self) -> WorkerPool:
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        error: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        if error is not None:  # Ctrl-C, or a task failed: the others need not finish
            self.terminate()
        self.shutdown()


__all__ = ["START_METHOD_VARIABLE", "WorkerPool", "start_method"]
