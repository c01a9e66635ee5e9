"""Where a study's runs execute: one after the other in this process, a local process pool, or
Ray tasks; each may draw progress bars by polling the database meanwhile."""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from contextlib import contextmanager
from multiprocessing import get_context
from typing import Any

from shared_autonomy.errors import ConfigError, DependencyNotInstalled
from shared_autonomy.store.database import StudyStore
from shared_autonomy.study.run import RunSpec, RunSummary, execute_run

Progress = Callable[[StudyStore, Sequence[RunSpec], Callable[[], bool]], None]
"""Called with the store, the runs and a ``done()`` probe while the runs execute (it may poll
the database to draw progress bars; see :mod:`shared_autonomy.cli.study`)."""


ENGINES = ("process", "ray")
"""What ``--backend`` may say: a local process pool or Ray tasks."""


def check_engine(workers: int, backend: str) -> None:
    """Refuse a worker count below 1 or an unknown backend, naming the flag."""
    if workers < 1:
        raise ConfigError(f"--workers {workers} must be at least 1")
    if backend not in ENGINES:
        raise ConfigError(f"--backend {backend!r} must be 'process' or 'ray'")


@contextmanager
def ray_session(workers: int, address: str | None) -> Iterator[Any]:
    """The ``ray`` module, initialised: joining ``address`` or a local Ray with ``workers``
    CPUs, shut down afterwards if this call started it (one already running is reused)."""
    try:
        import ray
    except ModuleNotFoundError:
        raise DependencyNotInstalled("Ray", "ray", "needed by --backend ray") from None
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
    # The runs write through the study's open store (opening one per run cost more than a
    # short run's episodes), in this thread: Ctrl-C lands here and stops the run in flight
    # at once (its half-played episode is replayed on resume).
    if progress is None:
        return [execute_run(spec, store=store) for spec in specs]
    # The progress bars poll the database from another thread meanwhile.
    finished = threading.Event()
    bars = threading.Thread(target=progress, args=(store, specs, finished.is_set), daemon=True)
    bars.start()
    try:
        return [execute_run(spec, store=store) for spec in specs]
    finally:
        finished.set()
        bars.join()


def run_pool(
    specs: Sequence[RunSpec],
    workers: int,
    store: StudyStore,
    progress: Progress | None,
) -> list[RunSummary]:
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn"))
    try:
        futures = [pool.submit(execute_run, spec) for spec in specs]
        if progress is not None:
            progress(store, specs, lambda: all(f.done() for f in futures))
        return [f.result() for f in as_completed(futures)]
    finally:
        # On Ctrl-C or a failed run, the runs not started are dropped (a rerun resumes them);
        # the runs in flight end first (Ctrl-C at a terminal interrupts them too).
        pool.shutdown(wait=True, cancel_futures=True)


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
