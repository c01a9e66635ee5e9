"""The spawned worker processes of the study, power and calibration pools, quiet on Ctrl-C.

A spawned process imports torch and the package before its first task (some 4 s), and a
Ctrl-C at a terminal reaches every process of the foreground job. Left as they are, the
workers would each print a traceback from the middle of their imports, and a task already
handed to a worker would still run to its end after the Ctrl-C. So the processes of a
:class:`SpawnPool` ignore Ctrl-C except while they run a task, refuse a task that reaches
them after the pool was shut down, and are ended at once when the pool is left on an
exception (:meth:`SpawnPool.terminate`).

This module imports only the standard library: a worker reads it to set itself up before it
unpickles its first task, whose imports (torch and most of the package, the bulk of the
start-up) then happen with Ctrl-C ignored. Only the first half-second or so (the
interpreter, the package's light top level and, under the command line, its parser, which
imports no torch) comes before.

>>> import operator
>>> with SpawnPool(1) as pool:
...     pool.submit(operator.add, 2, 3).result()
5
"""

from __future__ import annotations

import signal
from collections.abc import Callable
from concurrent.futures import CancelledError, Future, ProcessPoolExecutor
from multiprocessing import get_context
from types import TracebackType
from typing import Any, TypeVar

T = TypeVar("T")

_stopped: Any = None
"""In a worker: its pool's stop event (set when the pool is shut down)."""


def _start(stopped: Any) -> None:
    global _stopped
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _stopped = stopped


def _call(task: Callable[..., T], *args: Any) -> T:
    if _stopped is not None and _stopped.is_set():
        raise CancelledError("the pool was shut down before this task started")
    signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        return task(*args)
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)


class SpawnPool:
    """``processes`` spawned processes running tasks, interruptible by Ctrl-C only while they
    run one (the task's future then holds the ``KeyboardInterrupt``)."""

    def __init__(self, processes: int) -> None:
        context = get_context("spawn")
        self._stopped = context.Event()
        self._executor = ProcessPoolExecutor(
            max_workers=processes,
            mp_context=context,
            initializer=_start,
            initargs=(self._stopped,),
        )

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

    def __enter__(self) -> SpawnPool:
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


__all__ = ["SpawnPool"]
