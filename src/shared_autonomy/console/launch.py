"""Put a console together: the person's runs, their operator, the server (``serve`` uses it).

>>> from shared_autonomy.console.launch import default_report_dir, token_file
>>> default_report_dir("runs/console/study.sqlite").as_posix()
'runs/console/study-report'
>>> default_report_dir("postgresql://me@lab/replication").as_posix()
'report-replication'
>>> token_file("runs/console/study.sqlite").as_posix(), token_file("postgresql://lab/s1").name
('runs/console/study.token', 'console-s1.token')
>>> token_file("runs/console/study.sqlite", "experimenter").name
'study.experimenter.token'
"""

from __future__ import annotations

import os
import re
import secrets
from dataclasses import dataclass, replace
from pathlib import Path

from shared_autonomy.env.layout import load_layout
from shared_autonomy.errors import ConfigError
from shared_autonomy.robot.backend import RobotBackend
from shared_autonomy.store.lease import on_server, sqlite_path
from shared_autonomy.study.config import StudyConfig
from shared_autonomy.study.runner import RunSpec, prepare_human

from .app import create_app
from .lease import ParticipantLease, hold
from .security import PARTICIPANT, ConsoleConfig
from .server import ConsoleServer, bind
from .web_operator import WebOperator
from .worker import ParticipantWorker


def default_report_dir(db: str | Path) -> Path:
    """The report folder of one database: ``<name>-report/`` beside a database file,
    ``report-<database name>/`` in the working folder for a server URL. One per database, so
    that two studies in one folder never share (or show each other's) report."""
    text = str(db)
    if on_server(text):
        name = text.rsplit("/", 1)[-1].split("?", 1)[0] or "study"
        return Path(f"report-{re.sub(r'[^A-Za-z0-9._-]', '_', name)}")
    path = sqlite_path(text)
    return path.parent / f"{path.stem}-report"


def token_file(db: str | Path, role: str = PARTICIPANT) -> Path:
    """Where ``serve --keep-token`` keeps a database's console token of ``role``:
    ``<name>.token`` (the experimenter's ``<name>.experimenter.token``) beside a database
    file, ``console-<database name>.token`` in the working folder for a URL."""
    suffix = ".token" if role == PARTICIPANT else f".{role}.token"
    if on_server(db):
        return Path(f"console-{default_report_dir(db).name.removeprefix('report-')}{suffix}")
    path = sqlite_path(db)
    return path.with_name(f"{path.stem}{suffix}")


def stored_token(db: str | Path, role: str = PARTICIPANT) -> str:
    """The console token of ``role`` kept for ``db`` (made, readable by its owner only, on
    first use), so that a restarted console accepts the pages opened before the restart."""
    path = token_file(db, role)
    try:
        text = path.read_text(encoding="utf-8").strip()
    except FileNotFoundError:
        text = ""
    except OSError as error:
        raise ConfigError(f"--keep-token: cannot read {str(path)!r} ({error})") from None
    if len(text) >= 16:
        return text
    token = secrets.token_urlsafe(24)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        descriptor = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(descriptor, "w", encoding="utf-8") as handle:
            handle.write(token + "\n")
    except OSError as error:
        raise ConfigError(f"--keep-token: cannot write {str(path)!r} ({error})") from None
    return token


@dataclass
class Console:
    """A ready console: start it in the background (tests) or serve in the foreground."""

    settings: ConsoleConfig
    operator: WebOperator
    worker: ParticipantWorker
    server: ConsoleServer
    specs: list[RunSpec]
    done: dict[str, int]
    """Episodes already complete per experiment (a resumed participant)."""
    lease: ParticipantLease
    """Held until the console stops: no second console serves the same person
    (:mod:`~shared_autonomy.console.lease`)."""

    @property
    def url(self) -> str:
        return self.settings.url

    def start(self) -> Console:
        self.server.start()
        return self

    def stop(self) -> None:
        self.operator.close()
        self.server.stop()
        self.lease.release()

    def serve_forever(self) -> None:
        try:
            self.server.serve_forever()
        finally:
            self.operator.close()
            self.server.sock.close()
            self.lease.release()


def build_console(
    config: StudyConfig,
    db: str | Path,
    participant: str,
    host: str = "127.0.0.1",
    port: int = 8765,
    report_dir: Path | None = None,
    token: str | None = None,
    backend: RobotBackend | None = None,
    experimenter_token: str | None = None,
    write_report: bool = True,
) -> Console:
    """Open the study for ``participant`` (kind ``human``) and build the console serving it.

    ``token`` and ``experimenter_token`` set the participant's and the dashboard's tokens
    (default: fresh ones). Without ``write_report`` (``serve --no-report``) no analysis report
    is written when the participant has finished (``shared-autonomy analyze`` writes it later).

    ``backend`` executes the decisions instead of the study's ``robot`` (``serve --transport
    ros`` passes its :class:`~shared_autonomy.ros.backend.RosBackend`).

    Raises:
        ConfigError: a bad study setting, policy, database or address (names which).
    """
    if token is not None and len(token) < 16:  # checked before anything is created
        raise ConfigError(f"--token is {len(token)} characters: give at least 16")
    if experimenter_token is not None and len(experimenter_token) < 16:
        raise ConfigError(
            f"the experimenter's token is {len(experimenter_token)} characters: give at least 16"
        )
    store, _, specs = prepare_human(config, db, participant)
    try:
        done = {s.experiment: len(store.completed_lh_steps(s.run_id)) for s in specs}
        resuming = any(done.values()) or any(store.incomplete_lh_steps(s.run_id) for s in specs)
    finally:
        store.close()
    # Before anything of theirs is replayed (the worker discards a half-written episode).
    lease = hold(db, participant.strip())
    try:
        layout = load_layout(config.layout)
        operator = WebOperator(layout, participant=participant.strip(), procedure=config.procedure)
        if resuming:
            operator.expect_resume()
        report = report_dir if report_dir is not None else default_report_dir(db)
        sock = bind(host, port)
        settings = ConsoleConfig(host=host, port=int(sock.getsockname()[1]), report_dir=report)
        if token is not None:
            settings = replace(settings, token=token)
        if experimenter_token is not None:
            settings = replace(settings, experimenter_token=experimenter_token)
        # The link appears when this console writes the report: one left by an earlier session
        # (another participant's) is not offered.
        worker = ParticipantWorker(specs, operator, report if write_report else None, backend)
        app = create_app(operator, settings, worker)
        return Console(settings, operator, worker, ConsoleServer(app, sock), specs, done, lease)
    except BaseException:
        lease.release()
        raise
