"""Calibration from a database recorded through ``serve``'s path: a WebOperator answered in-process.

The participant is driven as the page drives the console: it reads the JSON snapshot the page
gets, decides as a :class:`SimulatedOperator` would on what that snapshot shows, and submits
signals (and questionnaire answers) to the :class:`WebOperator`, while the console's
:class:`ParticipantWorker` runs the study runner in its own thread. No browser is started.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import pytest
from sqlalchemy import func, select

from shared_autonomy.calibration import calibrate_from_db
from shared_autonomy.channels import Allowed, Moment, Prompt, WorldView
from shared_autonomy.cli import main
from shared_autonomy.console import ParticipantWorker, WebOperator
from shared_autonomy.env import load_layout
from shared_autonomy.operators import EpisodeStart, OperatorParams, SimulatedOperator
from shared_autonomy.store import StudyStore, schema
from shared_autonomy.study import StudyConfig, load_study_config
from shared_autonomy.study.runner import prepare_human

PERSON = OperatorParams(
    leniency=0.5, override_propensity=0.5, order=(1, 2, 0), goal_change_rate=0.0
)


def _cells(values: list[list[int]]) -> tuple[tuple[int, int], ...]:
    return tuple((int(r), int(t)) for r, t in values)


def prompt_of(snapshot: dict[str, Any]) -> Prompt:
    """The prompt the page shows, rebuilt from its JSON snapshot."""
    shown, world = snapshot["prompt"], snapshot["world"]
    allowed = {k: bool(shown["allowed"][k]) for k in ("rating", "override", "direct")}
    view = WorldView(
        cell=_cells([world["cell"]])[0],
        carried=int(world["carried"]),
        capacity=int(world["capacity"]),
        standing=_cells(world["remaining"]),
        storage=_cells([world["storage"]])[0],
        goal_space=(),
        mask=tuple(bool(m) for m in world["mask"]),
    )
    return Prompt(
        Moment(shown["moment"]),
        Allowed(**allowed),
        view,
        snapshot["experiment"],
        snapshot["lh_step"],
        shown["step"],
        proposal=shown["proposal"],
        overridden=tuple(shown["overridden"]),
    )


def record_a_person(db: Path, experiment: str, episodes: int) -> None:
    config = StudyConfig(name="pilot", experiments=(experiment,), participants=1, episodes=episodes)
    store, _, specs = prepare_human(config, db, "H01")
    store.close()
    layout = load_layout(config.layout)
    operator = WebOperator(layout, participant="H01", poll_s=0.01)
    worker = ParticipantWorker(specs, operator, report_dir=None)
    person = SimulatedOperator(PERSON, name="H01", seed=3)
    lh_step = None
    worker.start()
    deadline = time.monotonic() + 120
    try:
        while time.monotonic() < deadline:
            snapshot = operator.snapshot()
            phase = snapshot["phase"]
            if phase == "prompt":
                if snapshot["lh_step"] != lh_step:
                    lh_step = snapshot["lh_step"]
                    start = EpisodeStart(experiment, lh_step, 0, layout.objects, layout.storage)
                    person.begin_episode(start)
                refused = operator.submit(
                    snapshot["prompt"]["id"], person.respond(prompt_of(snapshot))
                )
                assert refused is None, refused
            elif phase == "questionnaire":
                assert (
                    operator.submit_questionnaire(snapshot["questionnaire"]["run"], [4] * 5) is None
                )
            elif phase in ("done", "error"):
                break
            else:
                time.sleep(0.002)
    finally:
        operator.close()
        worker.join(timeout=30)
    assert worker.error is None and snapshot["phase"] == "done", snapshot["message"]


@pytest.fixture(scope="module")
def pilot_db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    db = tmp_path_factory.mktemp("pilot") / "study.sqlite"
    record_a_person(db, "EXP-5", episodes=2)
    return db


def test_a_person_recorded_through_the_console_is_fitted(pilot_db: Path) -> None:
    fit = calibrate_from_db(pilot_db)
    assert fit.study == "pilot" and [p.name for p in fit.people] == ["H01"]
    person = fit.people[0]
    store = StudyStore(pilot_db, create=False)
    with store.session() as s:
        shown = s.scalar(select(func.count()).where(schema.Step.source != "human"))
        direct = s.scalar(select(func.sum(schema.Episode.n_direct)))
        kinds = s.scalars(select(schema.Participant.kind)).all()
    store.close()
    assert kinds == ["human"]
    assert person.proposals == shown and person.windows >= direct > 0
    assert sorted(person.order) == [0, 1, 2] and person.hypotheses == 12
    assert person.direct_rate == 1.0  # this person used every window the console opened
    for name, value in person.values().items():
        low, high = getattr(fit.population, name, (value, value))
        assert low <= value <= high, name
    assert "goal_change_rate" in fit.kept


def test_the_command_writes_the_population_around_the_people(
    pilot_db: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "population.toml"
    assert main(["calibrate", "--from-db", str(pilot_db), "--out", str(out)]) == 0
    text = out.read_text(encoding="utf-8")
    command = f"shared-autonomy calibrate --from-db {pilot_db} --out {out}"
    assert f"# command: {command}" in text
    assert "# H01: order [" in text and "goal changes" in text
    population = load_study_config(out).population
    assert 0.0 <= population.arc_first_share <= 1.0
    assert population.goal_change_rate == StudyConfig().population.goal_change_rate
    printed = capsys.readouterr().out
    assert "H01: order [" in printed and f"wrote {out}" in printed


def test_a_fitted_direct_rate_reaches_the_population_and_its_people() -> None:
    """People who never gave a direct action in their windows: the population used to drop
    their fitted ``direct_rate``, and its people steered at every window."""
    from types import SimpleNamespace

    from shared_autonomy.calibration.people import population_around
    from shared_autonomy.operators.population import PopulationConfig, draw_population

    values = {"leniency": 0.1, "override_propensity": 0.05, "feedback_noise": 0.0}
    values |= {"rationality": 4.0, "mistake_rate": 0.0, "direct_rate": 0.0, "skip_rate": 0.25}
    people = [SimpleNamespace(**values, arc_first=True)]
    population, kept = population_around(people)  # type: ignore[arg-type]
    assert population.direct_rate == (0.0, 0.02) and "direct_rate" not in kept
    assert all(p.params.direct_rate <= 0.02 for p in draw_population(5, 3, 0, population))
    assert "direct_rate" in population.settings()  # kept with the study's settings
    default = PopulationConfig()
    assert "direct_rate" not in default.settings()  # a study stored before it resumes
    assert {p.params.direct_rate for p in draw_population(5, 3, 0, default)} == {1.0}
    # Skipped ratings reach the population as well, around the people's fitted rate.
    assert population.skip_rate == (0.23, 0.27) and "skip_rate" in population.settings()
