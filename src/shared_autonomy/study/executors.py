"""Where a study's runs execute: one after the other in this process, on this process and
worker ones, or as Ray tasks; each may draw progress bars by polling the database meanwhile."""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, wait
from contextlib import contextmanager
from typing import Any

from shared_autonomy.errors import ConfigError, DependencyNotInstalled
from shared_autonomy.pool import WorkerPool, start_method
from shared_autonomy.store.database import StudyStore
from shared_autonomy.study.run import RunSpec, RunSummary, execute_run

Progress = Callable[[StudyStore, Sequence[RunSpec], Callable[[], bool]], None]
"""Called with the store, the runs and a ``done()`` probe while the runs execute (it may poll
the database to draw progress bars; see :mod:`shared_autonomy.cli.study`)."""


ENGINES = ("process", "ray")
"""What ``--backend`` may say: a local process pool or Ray tasks."""


def check_engine(workers: int, backend: str) -> None:
    """Refuse a worker count below 1, an unknown backend, or (for worker processes) a bad
    ``SHARED_AUTONOMY_START_METHOD``, naming the flag or the variable."""
    if workers < 1:
        raise ConfigError(f"--workers {workers} must be at least 1")
    if backend not in ENGINES:
        raise ConfigError(f"--backend {backend!r} must be 'process' or 'ray'")
    if workers > 1 and backend == "process":
        start_method()


def ray_module() -> Any:
    """The ``ray`` module (extra ``ray``), or a :class:`DependencyNotInstalled` naming it."""
    try:
        import ray
    except ModuleNotFoundError:
        raise DependencyNotInstalled("Ray", "ray", "needed by --backend ray") from None
    return ray


@contextmanager
def ray_session(workers: int, address: str | None) -> Iterator[Any]:
    """The ``ray`` module, initialised: joining ``address`` or a local Ray with ``workers``
    CPUs, shut down afterwards if this call started it (one already running is reused)."""
    ray = ray_module()
    started = not ray.is_initialized()
    if started:
        if address:
            ray.init(address=address, log_to_driver=False)
        else:
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
    try:
        yield ray
    finally:
        if started:
            ray.shutdown()


def run_serial(
    specs: Sequence[RunSpec],
    store: StudyStore,
    progress: Progress | None,
) -> list[RunSummary]:
    """The runs one after the other in this process."""
    return run_pool(specs, 1, store, progress)


def run_pool(
    specs: Sequence[RunSpec],
    workers: int,
    store: StudyStore,
    progress: Progress | None,
) -> list[RunSummary]:
    """The runs on ``workers`` processes: this one and ``workers − 1`` worker ones, each
    taking the next run not started.

    The workers are made first, before any thread here starts and with the store's
    connections closed (:mod:`shared_autonomy.pool`: forked, they are up at once; spawned,
    they import and load the compiled kernels for some 5 s, much of a short study, while this
    process runs runs). This process's runs write through the study's open store (opening one
    per run cost more than a short run's episodes), in this thread: Ctrl-C lands here and
    stops the run in flight at once (its half-played episode is replayed on resume). The
    progress bars poll the database from another thread meanwhile.
    """
    runs = _Runs(specs)
    finished = threading.Event()
    bars = dispatcher = None
    try:
        if workers > 1 and len(specs) > 1:
            # No connection crosses a fork (the store reconnects when next used); the study
            # runner's lease stays held (close() would release it for the study's whole run).
            store.disconnect()
            runs.pool = WorkerPool(min(workers, len(specs)) - 1)
        if progress is not None:
            bars = threading.Thread(
                target=progress, args=(store, specs, finished.is_set), daemon=True
            )
            bars.start()
        spec = runs.take()  # this process's first, before the workers take any
        if runs.pool is not None:
            dispatcher = threading.Thread(target=runs.dispatch, args=(runs.pool,), daemon=True)
            dispatcher.start()
        while spec is not None:
            runs.done(execute_run(spec, store=store))
            spec = runs.take()
    except BaseException:  # Ctrl-C, or a run failed here
        runs.abort()
        raise
    finally:
        if dispatcher is not None:
            dispatcher.join()
        elif runs.pool is not None:  # this process took every run, or stopped at its first
            runs.pool.shutdown()
        finished.set()
        if bars is not None:
            bars.join()
    return runs.summaries()


class _Runs:
    """The runs of :func:`run_pool`: those not started, those done, and the worker processes'
    share (:meth:`dispatch`, in its own thread)."""

    def __init__(self, specs: Sequence[RunSpec]) -> None:
        self._waiting = list(reversed(specs))
        self._done: list[RunSummary] = []
        self._lock = threading.Lock()
        self._stopped = False
        self._failure: BaseException | None = None
        self.pool: WorkerPool | None = None
        """The worker processes (set before any thread starts), if any."""

    def take(self) -> RunSpec | None:
        """The next run not started; None when there is none, or after :meth:`abort`."""
        with self._lock:
            if self._stopped or not self._waiting:
                return None
            return self._waiting.pop()

    def done(self, summary: RunSummary) -> None:
        with self._lock:
            self._done.append(summary)

    def abort(self) -> None:
        """Start no more runs, and end the worker processes now (Ctrl-C, or a run failed;
        a run cut short is resumed by the next call, as after a crash)."""
        with self._lock:
            self._stopped = True
            if self.pool is not None:
                self.pool.terminate()

    def summaries(self) -> list[RunSummary]:
        """The runs done; re-raises a worker process's failure."""
        if self._failure is not None:
            raise self._failure
        return list(self._done)

    def dispatch(self, pool: WorkerPool) -> None:
        """Keep one run in flight on each of ``pool``'s processes until none is left (then
        wait for those in flight) or :meth:`abort`; then shut the pool down."""
        running: set[Future[RunSummary]] = set()
        try:
            while True:
                while len(running) < pool.processes and (spec := self.take()) is not None:
                    running.add(pool.submit(execute_run, spec))
                if not running:
                    return
                ready, _ = wait(running, return_when=FIRST_COMPLETED)
                for future in ready:
                    running.discard(future)
                    self.done(future.result())
        except BaseException as error:  # a failed run (or one cut short by abort)
            if self._failure is None and not self._stopped:
                self._failure = error
            self.abort()
        finally:
            pool.shutdown()


def run_ray(
    specs: Sequence[RunSpec],
    workers: int,
    address: str | None,
    store: StudyStore,
    progress: Progress | None,
) -> list[RunSummary]:
    with ray_session(workers, address) as ray:
        task = ray.remote(num_cpus=1)(execute_run)
        refs = [task.remote(spec) for spec in specs]
        if progress is not None:

            def finished() -> bool:
                ready, _ = ray.wait(refs, num_returns=len(refs), timeout=0)
                return len(ready) == len(refs)

            progress(store, specs, finished)
        return list(ray.get(refs))
