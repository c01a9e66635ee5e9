"""``run_power``: every replicate (resuming what the folder holds), then the power files.

The output folder holds ``power_settings.json`` (what the analysis is, checked on a rerun),
``replicates/`` (one database and, once finished, one record per replicate), and the answer:
``power.json``, ``power.csv`` and ``power.png``. Interrupting and rerunning the same command
continues: finished replicates are read from their records, an unfinished one resumes in its
database from its last complete episode, exactly as ``shared-autonomy study`` does.
"""

from __future__ import annotations

import csv
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, wait
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from shared_autonomy import json_values
from shared_autonomy.errors import ConfigError
from shared_autonomy.files import replacing
from shared_autonomy.pool import WorkerPool
from shared_autonomy.power.config import PowerConfig
from shared_autonomy.power.figure import write_power_figure
from shared_autonomy.power.replicate import (
    ReplicateSpec,
    read_record,
    remove_database,
    run_replicate,
    write_atomically,
)
from shared_autonomy.power.summary import PowerResult, summarise
from shared_autonomy.study.executors import check_engine, ray_module, ray_session

Progress = Callable[[int, int], None]
"""Called with (replicates finished, replicates in all): first once the workers are up (so a
display started then, with its refresh thread, does not make the pool spawn rather than fork
its workers, see :mod:`shared_autonomy.pool`), then as replicates finish."""

SETTINGS_FILE = "power_settings.json"


@dataclass(frozen=True)
class PowerOutcome:
    result: PowerResult
    files: tuple[Path, ...]
    ran: int
    """Replicates run (or resumed) by this call; the others were read from their records."""


def run_power(
    config: PowerConfig,
    out: str | Path,
    workers: int = 1,
    backend: str = "process",
    ray_address: str | None = None,
    progress: Progress | None = None,
) -> PowerOutcome:
    """Run the replicates the folder ``out`` does not hold yet, then write the power files.

    Args:
        workers: replicates at once (each in its own process).
        backend: ``process`` (a local process pool) or ``ray`` (one Ray task per replicate;
            ``ray_address`` joins a cluster).
    """
    check_engine(workers, backend)
    if backend == "ray":
        ray_module()  # installed, before anything is written
    # Absolute paths: a worker (a Ray task on another node) writes where the driver reads,
    # and reads the policy and layout files the driver named.
    folder = Path(out).resolve()
    replicates = folder / "replicates"
    _claim(folder, config)
    replicates.mkdir(exist_ok=True)
    portable = replace(config, study=config.study.with_absolute_files())
    specs = [ReplicateSpec(portable, i, str(replicates)) for i in range(config.replicates)]
    records: dict[int, dict[str, Any]] = {}
    for spec in specs:
        record = read_record(spec.record)
        if record is not None:
            records[spec.index] = record
            if record.get("database_kept") is False:  # stopped between record and removal
                remove_database(spec)
    todo = [s for s in specs if s.index not in records]
    total = len(specs)

    def report() -> None:
        if progress is not None:
            progress(len(records), total)

    def finished(spec: ReplicateSpec, record: dict[str, Any]) -> None:
        records[spec.index] = record
        if read_record(spec.record) is None:  # a worker whose folder is not the driver's
            write_atomically(spec.record, record)
        report()

    if backend == "ray":
        report()
        _run_ray(todo, workers, ray_address, finished)
    elif workers == 1 or len(todo) <= 1:
        report()
        for spec in todo:
            finished(spec, run_replicate(spec))
    else:
        _run_pool(todo, workers, finished, report)
    result = summarise(config, [records[i] for i in range(total)])
    return PowerOutcome(result, write_power_files(result, folder), len(todo))


def _claim(folder: Path, config: PowerConfig) -> None:
    """Make ``folder`` this analysis's, or check that it already is (the settings are
    resolved first: a policy that cannot be read leaves no folder behind)."""
    identity = json_values.loads(json_values.dumps(config.identity()))
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise ConfigError(f"--out {str(folder)!r}: cannot create the folder ({error})") from None
    path = folder / SETTINGS_FILE
    if path.exists():
        try:
            written = json_values.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            written = None
        stored = _with_later_keys(written, identity)
        if isinstance(stored, dict) and stored.get("version") != identity["version"]:
            raise ConfigError(
                f"--out {str(folder)!r} holds a power analysis run by shared-autonomy "
                f"{stored.get('version')}, and this is {identity['version']}: its replicates "
                "would pool two versions' figures; give another --out (or continue it with "
                f"shared-autonomy {stored.get('version')})"
            )
        if stored == identity and written != identity:
            write_atomically(path, identity)  # the keys kept since, from now on
        if stored != identity:
            differ = _differences(stored, identity)
            raise ConfigError(
                f"--out {str(folder)!r} holds a power analysis with other settings (they differ "
                f"in: {', '.join(differ) or 'the file itself'}): rerun with the same settings to "
                "continue it, or give another --out"
            )
        return
    if any(folder.iterdir()):
        raise ConfigError(
            f"--out {str(folder)!r} is not empty and holds no power analysis: give an empty or "
            "new folder"
        )
    write_atomically(path, identity)


def _with_later_keys(stored: Any, identity: dict[str, Any]) -> Any:
    """The settings of a folder written before the policy's hash and the package version were
    kept, with this run's: its file's name is all such a folder can match."""
    if not isinstance(stored, dict):
        return stored
    filled = {"version": identity["version"], **stored}
    old = filled.get("study")
    if isinstance(old, dict) and "policy_sha256" not in old:
        filled["study"] = {**old, "policy_sha256": identity["study"]["policy_sha256"]}
    return filled


def _differences(stored: Any, wanted: dict[str, Any]) -> list[str]:
    """The settings in which ``stored`` differs from ``wanted``: ``study.policy_sha256``, say."""
    if not isinstance(stored, dict):
        return []
    out = []
    for key, value in wanted.items():
        if stored.get(key) == value:
            continue
        inner = stored.get(key)
        if isinstance(value, dict) and isinstance(inner, dict):
            out += [f"{key}.{k}" for k in value if inner.get(k) != value[k]] or [key]
        else:
            out.append(key)
    return sorted(out)


def _run_pool(
    specs: Sequence[ReplicateSpec],
    workers: int,
    finished: Callable[[ReplicateSpec, dict[str, Any]], None],
    started: Callable[[], None],
) -> None:
    with WorkerPool(workers) as pool:
        started()
        running: dict[Future[dict[str, Any]], ReplicateSpec] = {
            pool.submit(run_replicate, spec): spec for spec in specs
        }
        while running:
            done, _ = wait(running, return_when=FIRST_COMPLETED)
            for future in done:
                finished(running.pop(future), future.result())


def _run_ray(
    specs: Sequence[ReplicateSpec],
    workers: int,
    address: str | None,
    finished: Callable[[ReplicateSpec, dict[str, Any]], None],
) -> None:
    with ray_session(workers, address) as ray:
        task = ray.remote(num_cpus=1)(run_replicate)
        running = {task.remote(spec): spec for spec in specs}
        while running:
            ready, _ = ray.wait(list(running), num_returns=1)
            for ref in ready:
                finished(running.pop(ref), ray.get(ref))


def write_power_files(result: PowerResult, folder: Path) -> tuple[Path, ...]:
    """``power.json``, ``power.csv`` and ``power.png`` of ``result`` into ``folder``."""
    json_path = folder / "power.json"
    write_atomically(json_path, result.to_json())
    csv_path = folder / "power.csv"
    rows = result.rows()
    with replacing(csv_path) as partial, partial.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    figure = write_power_figure(result, folder / "power.png")
    return json_path, csv_path, figure
