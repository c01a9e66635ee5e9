"""The participant's runs in a thread: the same runner a simulated study uses, a person's operator.

:class:`ParticipantWorker` runs each of the person's runs (one per experiment, in the study's
order) with :func:`~shared_autonomy.study.runner.execute_run`, passing the console's
:class:`~shared_autonomy.console.WebOperator` as the operator and its questionnaire, so every
step, episode, update, checkpoint and answer lands in the study database exactly as for a
simulated participant. Interrupted, it leaves committed work in place; the next
``shared-autonomy serve`` on the same database resumes the run (a half-written episode is
replayed). When all runs are done it writes the analysis report next to the database.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Sequence
from pathlib import Path

from shared_autonomy.channels import get_experiment
from shared_autonomy.robot.backend import RobotBackend
from shared_autonomy.store.database import StudyStore
from shared_autonomy.study.runner import RunSpec, execute_run

from .web_operator import ConsoleClosed, RunInfo, WebOperator

log = logging.getLogger(__name__)

#: Where the page finds the report (served by the console from the report folder).
REPORT_URL = "report/report.html"


def _interrupted(spec: RunSpec) -> list[int]:
    """LH steps of the run's episodes that a stopped console left half-written."""
    store = StudyStore(spec.db)
    try:
        return store.incomplete_lh_steps(spec.run_id)
    finally:
        store.close()


class ParticipantWorker(threading.Thread):
    """Runs ``specs`` one after the other for the person at the console.

    Args:
        specs: the participant's runs (from :func:`~shared_autonomy.study.runner.prepare_human`).
        operator: the console's operator.
        report_dir: where the analysis report goes when every run is done (``None``: none).
        backend: the robot executing the decisions (``None``: the study's ``robot``).
    """

    def __init__(
        self,
        specs: Sequence[RunSpec],
        operator: WebOperator,
        report_dir: Path | None,
        backend: RobotBackend | None = None,
    ) -> None:
        super().__init__(name="shared-autonomy-participant", daemon=True)
        self.specs = list(specs)
        self.operator = operator
        self.report_dir = report_dir
        self.backend = backend
        self.error: BaseException | None = None

    def run(self) -> None:
        operator = self.operator
        parts = sum(1 for spec in self.specs if spec.practice is None)
        part = 0
        try:
            for index, spec in enumerate(self.specs):
                experiment = get_experiment(spec.protocol)
                part += spec.practice is None
                operator.begin_run(
                    RunInfo(
                        run_id=spec.run_id,
                        experiment=spec.experiment,
                        index=index,
                        total=len(self.specs),
                        episodes=spec.episodes,
                        learning=spec.config.lhft and experiment.lhft,
                        protocol=spec.practice,
                        part=part if spec.practice is None else 0,
                        parts=parts,
                    )
                )
                operator.expect_replay(_interrupted(spec))
                execute_run(
                    spec,
                    on_episode=self._gate(spec),
                    operator=operator,
                    questionnaire=operator.ask_questionnaire,
                    backend=self.backend,
                )
            note = self._report()
            operator.set_phase("done", "Thank you: the study is complete." + note)
        except ConsoleClosed:
            return
        except Exception as error:  # the page must say why the study stopped
            log.exception("the participant's runs stopped")
            self.error = error
            operator.set_phase("error", f"the study stopped: {type(error).__name__}: {error}")

    def _gate(self, spec: RunSpec) -> Callable[[int], None] | None:
        """Between two episodes of ``spec``'s run, where the study asks: wait for Continue."""
        episodes = spec.episodes
        if spec.config.procedure.gate == "none":
            return None

        def gate(lh_step: int) -> None:
            if lh_step + 1 < episodes:  # after the last, the questionnaire follows
                self.operator.wait_at_gate(lh_step + 1, episodes)

        return gate

    def _report(self) -> str:
        """Write the report; return a note for the page if it could not be written."""
        if self.report_dir is None or not self.specs:
            return ""
        from shared_autonomy.analysis import analyze, load_study

        self.operator.set_phase("report", "writing the analysis report…")
        try:
            analyze(load_study(self.specs[0].db), self.report_dir)
        except Exception as error:  # a report that cannot be written must not lose the study
            log.exception("the analysis report could not be written")
            return f" (the analysis report could not be written: {error})"
        self.operator.set_report(REPORT_URL)
        return ""
