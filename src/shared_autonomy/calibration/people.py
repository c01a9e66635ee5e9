"""Calibration from a study database of real people: fit each, then draw a population around them.

Every participant of kind ``human`` (recorded by ``shared-autonomy serve``) is fitted by
:func:`~.likelihood.fit_person` on all their complete episodes, every experiment together
(the model's parameters do not depend on the experiment). The population then spans the
fitted people: each range is their ``min .. max`` widened by :data:`WIDEN` of the span (at
least :data:`MARGIN`), clipped to the parameter's bounds; ``arc_first_share`` is the share of
arc-first people (a person whose route the data cannot tell counts half). A parameter no
person's data says anything about keeps the range of the base population, and so does
``goal_change_rate``, which the likelihood does not model.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from shared_autonomy.channels import get_experiment
from shared_autonomy.env.layout import Layout, load_layout
from shared_autonomy.errors import ConfigError, SharedAutonomyError
from shared_autonomy.operators.population import PopulationConfig
from shared_autonomy.store import schema
from shared_autonomy.store.database import StudyStore
from shared_autonomy.store.upgrade import readable_columns

from .likelihood import RATIONALITY_BOUNDS, FittedPerson, fit_person
from .records import EpisodeAnswers, StepRecord, episode_answers

_STEP_COLUMNS = {"source", "cell_r", "cell_theta", "action", "rating", "override", "obs"}
"""The step columns a person's answers are read from."""
WIDEN = 0.1
"""Each fitted range is widened by this share of its span on both sides."""
MARGIN = {"rationality": 0.5}
"""Smallest widening on each side (0.02 for the probabilities)."""
_PROBABILITY_MARGIN = 0.02
#: PopulationConfig fields fitted from people, and the bounds their ranges stay within (those
#: of the fit: a range does not reach where no fit can land).
POPULATION_FIELDS = {
    "leniency": (0.0, 1.0),
    "override_propensity": (0.0, 1.0),
    "feedback_noise": (0.0, 1.0),
    "rationality": RATIONALITY_BOUNDS,
    "mistake_rate": (0.0, 1.0),
    "direct_rate": (0.0, 1.0),
    "skip_rate": (0.0, 1.0),
}


@dataclass(frozen=True)
class PersonAnswers:
    """Everything one person answered in a study, episode by episode."""

    name: str
    episodes: tuple[EpisodeAnswers, ...]


@dataclass(frozen=True)
class PeopleFit:
    """The fitted people, the population drawn around them, and what kept its base range."""

    study: str
    source: str
    people: tuple[FittedPerson, ...]
    population: PopulationConfig
    kept: tuple[str, ...]
    """Population fields left at the base population's ranges (no evidence, or not fitted)."""


def study_layout(stored_name: str, stored_sha: str | None, layout_arg: str | None) -> Layout:
    """The layout a study was recorded in: its shipped name, or the file ``layout_arg``.

    Raises:
        ConfigError: the layout cannot be found, or its contents are not the study's.
    """
    try:
        layout = load_layout(layout_arg or stored_name)
    except SharedAutonomyError as error:
        if layout_arg is not None:
            raise ConfigError(f"--layout {layout_arg!r}: {error}") from None
        raise ConfigError(
            f"the study's layout {stored_name!r} is not a shipped layout: pass its file with "
            "--layout"
        ) from None
    digest = hashlib.sha256(repr(layout).encode()).hexdigest()
    if stored_sha is not None and digest != stored_sha:
        named = f"--layout {layout_arg!r}" if layout_arg else f"layout {stored_name!r}"
        raise ConfigError(
            f"{named} is not the layout the study was recorded in (its contents differ from "
            "the study's settings): pass the study's own layout file with --layout"
        )
    return layout


def read_people(
    db: str | Path, layout_arg: str | None = None
) -> tuple[str, Layout, list[PersonAnswers]]:
    """The study's name, layout and every human participant's answers.

    Raises:
        ConfigError: no such database, no human participant, or no complete episode.
    """
    text = str(db)
    if "://" not in text and Path(text).is_dir():
        raise ConfigError(
            f"--from-db {text!r} is a folder: give the study database in it, e.g. "
            f"{str(Path(text) / 'study.sqlite')!r}"
        )
    if "://" not in text and not Path(text).is_file():
        raise ConfigError(
            f"--from-db {text!r}: no such file; give a study database written by "
            "`shared-autonomy serve` (or `study`)"
        )
    store = StudyStore(db, create=False)
    try:
        with store.session() as s:
            study = s.scalars(select(schema.Study)).first()
            if study is None:
                raise ConfigError(f"--from-db {text!r} holds no study")
            layout = study_layout(study.layout, study.settings.get("layout_sha256"), layout_arg)
            humans = s.scalars(
                select(schema.Participant)
                .where(schema.Participant.kind == "human")
                .order_by(schema.Participant.id)
            ).all()
            if not humans:
                kinds = sorted(set(s.scalars(select(schema.Participant.kind)).all()))
                raise ConfigError(
                    f"--from-db {text!r} has no participant of kind 'human' (kinds there: "
                    f"{', '.join(kinds) or 'none'}): record people with `shared-autonomy serve`"
                    " first, or calibrate on target figures with --target"
                )
            people = [_answers_of(s, p, layout, text) for p in humans]
            name = study.name
    finally:
        store.close()
    people = [p for p in people if p.episodes]
    if not people:
        raise ConfigError(
            f"--from-db {text!r}: its human participants have no complete episode yet"
        )
    return name, layout, people


def _answers_of(
    s: Session, person: schema.Participant, layout: Layout, source: str
) -> PersonAnswers:
    # Only the columns read, under today's names: a database of an earlier version is read
    # as it is (opened to be read, it is never upgraded).
    bind = s.get_bind()
    episode_columns = readable_columns(bind, schema.Episode, only={"id", "lh_step", "n_direct"})
    step_columns = readable_columns(bind, schema.Step, only=_STEP_COLUMNS)
    rows = s.execute(
        select(schema.Run.experiment, *episode_columns)
        .join(schema.Episode, schema.Episode.run_id == schema.Run.id)
        .where(schema.Run.participant_id == person.id, schema.Episode.status == "complete")
        .order_by(schema.Run.position, schema.Episode.lh_step)
    ).all()
    episodes = []
    for episode in rows:
        experiment = episode.experiment
        steps = s.execute(
            select(*step_columns)
            .where(schema.Step.episode_id == episode.id)
            .order_by(schema.Step.step)
        ).all()
        records = [
            StepRecord(
                row.source,
                (row.cell_r, row.cell_theta),
                row.action,
                row.rating,
                row.override,
                np.frombuffer(row.obs, dtype="<f4"),
            )
            for row in steps
        ]
        where = f"{source}: participant {person.name!r}, {experiment} LH step {episode.lh_step}"
        episodes.append(
            episode_answers(layout, get_experiment(experiment), records, episode.n_direct, where)
        )
    return PersonAnswers(person.name, tuple(episodes))


def population_around(
    people: Sequence[FittedPerson], base: PopulationConfig | None = None
) -> tuple[PopulationConfig, tuple[str, ...]]:
    """The population spanning ``people`` (see the module); also the fields left at ``base``."""
    base = base or PopulationConfig()
    values: dict[str, Any] = {}
    kept = []
    for name, (lower, upper) in POPULATION_FIELDS.items():
        fitted = [v for p in people if (v := getattr(p, name)) is not None]
        if not fitted:
            kept.append(name)
            continue
        low, high = min(fitted), max(fitted)
        margin = max(WIDEN * (high - low), MARGIN.get(name, _PROBABILITY_MARGIN))
        values[name] = (
            round(max(lower, low - margin), 3),
            round(min(upper, high + margin), 3),
        )
    routes = [0.5 if p.arc_first is None else float(p.arc_first) for p in people]
    values["arc_first_share"] = round(sum(routes) / len(routes), 3)
    kept += [f.name for f in fields(base) if f.name not in values and f.name not in kept]
    return replace(base, **values), tuple(kept)


def calibrate_from_db(db: str | Path, layout_arg: str | None = None) -> PeopleFit:
    """Fit every human participant of the study database ``db``; see the module."""
    name, layout, answers = read_people(db, layout_arg)
    people = tuple(fit_person(p.name, p.episodes, layout.objects) for p in answers)
    population, kept = population_around(people)
    return PeopleFit(name, str(db), people, population, kept)
