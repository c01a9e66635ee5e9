"""``shared-autonomy serve --transport ros``: the console's study runner with the person on
``/joy`` and the arm behind the ROS topics.

:func:`build_ros_console` is :func:`~shared_autonomy.console.build_console` with a
:class:`~shared_autonomy.ros.backend.RosBackend` executing every decision and a
:class:`~shared_autonomy.ros.operator.RosOperator` feeding the controller's presses to the
console's operator: the same database, resume, questionnaire (on the console page, which
keeps working beside ROS) and report.

The study stops — its committed steps kept, the step under way not recorded — when the arm
does not report arrival in time or the master stops answering; :meth:`RosConsole.serve_forever`
then returns 1 with :attr:`RosConsole.stopped` saying why, and serving again resumes.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from pathlib import Path

from shared_autonomy.console.launch import Console, build_console
from shared_autonomy.errors import SharedAutonomyError
from shared_autonomy.study.config import StudyConfig

from .backend import RosBackend
from .node import check_registered_master, init_node, shutdown
from .operator import RosOperator

NODE = "shared_autonomy_study"
"""The study's node name."""


@dataclass
class RosConsole:
    """A console whose participant and arm are on ROS."""

    console: Console
    backend: RosBackend
    controller: RosOperator
    stopped: str | None = None
    """Why the study stopped early (the arm or the master lost), ``None`` while it runs."""
    _watch: threading.Thread | None = field(default=None, repr=False)
    _done: threading.Event = field(default_factory=threading.Event, repr=False)

    @property
    def url(self) -> str:
        return self.console.url

    def start(self) -> RosConsole:
        """Serve in the background (tests): the page, the runner and the watch."""
        self.console.start()
        self._start_watch()
        return self

    def serve_forever(self) -> int:
        """Serve until Ctrl-C (0) or until the study stops on a lost arm or master (1)."""
        self._start_watch()
        try:
            self.console.serve_forever()
        finally:
            self._done.set()
            shutdown("the console stopped")
        return 0 if self.stopped is None else 1

    def stop(self) -> None:
        self._done.set()
        self.console.stop()
        self.controller.close()
        self.backend.close()

    def _start_watch(self) -> None:
        if self._watch is None:
            self._watch = threading.Thread(target=self._watching, name="ros-watch", daemon=True)
            self._watch.start()

    def _watching(self) -> None:
        period = self.backend.config.master_check_s
        worker, operator = self.console.worker, self.console.operator
        while not self._done.wait(period):
            if worker.ident is not None and not worker.is_alive():
                if worker.error is not None:
                    self._stop(f"{type(worker.error).__name__}: {worker.error}")
                return
            try:
                check_registered_master(timeout_s=max(period, 1.0))
            except SharedAutonomyError as error:
                operator.set_phase("error", f"the study stopped: {error}")
                operator.close()  # a waiting prompt ends; committed steps stay
                self._stop(str(error))
                return

    def _stop(self, reason: str) -> None:
        self.stopped = reason
        self.controller.say(f"the study stopped: {reason}")
        self.console.server.server.should_exit = True


def build_ros_console(
    config: StudyConfig,
    db: str | Path,
    participant: str,
    host: str = "127.0.0.1",
    port: int = 8765,
    report_dir: Path | None = None,
    token: str | None = None,
    experimenter_token: str | None = None,
    write_report: bool = True,
) -> RosConsole:
    """Open the study for ``participant`` with the ROS operator and backend (the master from
    ``ROS_MASTER_URI``; the mapping, topics and time limits from ``config.ros``).

    Raises:
        MasterUnavailable: the master does not answer.
        ConfigError: what :func:`~shared_autonomy.console.build_console` refuses.
    """
    init_node(NODE)
    backend = RosBackend(config.layout, config.ros, node=NODE)
    console = build_console(
        config, db, participant, host=host, port=port, report_dir=report_dir, token=token,
        backend=backend, experimenter_token=experimenter_token, write_report=write_report,
    )  # fmt: skip
    controller = RosOperator(console.operator, config.ros, node=NODE)
    return RosConsole(console, backend, controller)
