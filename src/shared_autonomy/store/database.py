"""The study database: every step durable before the next one starts, nothing recorded lost.

SQLite by default (a path; WAL journal, so readers never block the writer and a killed
process loses nothing committed), PostgreSQL through a URL (``postgresql://…``; the
``psycopg`` driver is used), see :mod:`~shared_autonomy.store.url`. A database written by an
earlier version is brought to today's tables on opening (:mod:`~shared_autonomy.store.upgrade`).

>>> import tempfile, pathlib
>>> folder = pathlib.Path(tempfile.mkdtemp())
>>> store = StudyStore(folder / "study.sqlite")
>>> record = StudyRecord("demo", 0, "paper", "base", "ab" * 32, ["EXP-1"], 1, 2, {})
>>> study = store.open_study(record)
>>> store.open_study(record) == study
True
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from sqlalchemy import (
    Connection,
    Engine,
    create_engine,
    delete,
    event,
    func,
    insert,
    inspect,
    select,
    text,
    update,
)
from sqlalchemy.exc import DatabaseError, OperationalError
from sqlalchemy.orm import Session

from shared_autonomy import json_values
from shared_autonomy.errors import ConfigError
from shared_autonomy.session.timing import PromptTime
from shared_autonomy.store import schema
from shared_autonomy.store.lease import Lease
from shared_autonomy.store.rows import FINISH_EPISODE, insert_steps, update_row
from shared_autonomy.store.upgrade import ADDED_EPISODE_COLUMNS as ADDED_EPISODE_COLUMNS
from shared_autonomy.store.upgrade import upgrade
from shared_autonomy.store.url import database_url as database_url
from shared_autonomy.store.url import shown_url, sqlite_pragmas, sqlite_read_pragmas
from shared_autonomy.transitions import Transition


@dataclass(frozen=True)
class StudyRecord:
    """The identity and settings of a study, as stored in its ``study`` row."""

    name: str
    seed: int
    layout: str
    policy: str
    policy_sha256: str
    experiments: list[str]
    participants: int
    episodes: int
    settings: dict[str, Any]


@dataclass(frozen=True)
class EpisodeMetrics:
    """Per-episode metrics of paper §6.3, as stored in the ``episode`` row."""

    success: bool
    truncated: bool
    episode_length: int
    n_executed: int
    """Actions that moved the world (the length without the overridden ones)."""
    n_positive: int
    """+1 ratings."""
    n_negative: int
    """−1 ratings."""
    n_overrides: int
    n_direct: int
    """Direct actions the human gave (at plan starts and after overrides)."""
    n_shown: int
    """Autonomous actions shown to the person (records whose source is not ``human``)."""
    satisfaction: float
    """Positive evaluations per autonomous action shown."""
    override_rate: float
    """Overrides per autonomous action shown."""
    satisfaction_per_length: float
    """The paper's literal satisfaction: positive evaluations per episode length."""
    override_rate_per_length: float
    """The paper's literal override rate: overrides per episode length."""
    task_return: float
    elapsed_s: float
    ended_by: str | None = None
    """``experimenter`` when the dashboard ended the episode early."""


@dataclass(frozen=True)
class FinishedEpisode:
    """An episode played, to be stored: its id (:meth:`StudyStore.begin_episode`), metrics,
    update statistics (``None`` without an update) and, when not committed step by step, its
    step records."""

    episode_id: int
    metrics: EpisodeMetrics
    update_stats: dict[str, Any] | None
    steps: Sequence[Transition] = ()


class StudyStore:
    """Reads and writes one study database."""

    def __init__(self, target: str | Path, create: bool = True) -> None:
        """Open the database at ``target``; ``create=False`` opens an existing study only."""
        self.url = database_url(target, create=create)
        self.engine: Engine = create_engine(
            self.url, future=True, json_serializer=json_values.dumps,
            json_deserializer=json_values.loads,
        )  # fmt: skip
        if self.url.drivername.startswith("sqlite"):
            event.listen(self.engine, "connect", sqlite_pragmas if create else sqlite_read_pragmas)
        shown = shown_url(target)  # as the user gave it (not the read-only URI made of it)
        try:
            if create:
                schema.Base.metadata.create_all(self.engine)
                upgrade(self.engine)
            elif not inspect(self.engine).has_table(schema.Study.__tablename__):
                self.engine.dispose()
                raise ConfigError(f"the database {shown} holds no study: run a study into it first")
        except OperationalError as error:
            self.engine.dispose()
            raise ConfigError(f"cannot open the study database {shown}: {error.orig}") from None
        except DatabaseError as error:  # e.g. a text file named study.sqlite
            self.engine.dispose()
            if getattr(error.orig, "sqlstate", None) == "42501":  # insufficient_privilege
                why = str(error.orig).splitlines()[0]
                raise ConfigError(
                    f"the database role of {shown} may not create the study's tables ({why}): "
                    "grant it CREATE on the schema, e.g. GRANT CREATE ON SCHEMA public TO "
                    "<role> (PostgreSQL 15 and later grant it to the database's owner only), "
                    "or use a database the role owns"
                ) from None
            raise ConfigError(
                f"{shown} is not a study database ({error.orig}): give the file `study` wrote"
            ) from None

        self._pending: dict[int, dict[str, Any]] = {}
        """Episodes begun ``deferred``, by placeholder id: their rows as far as known."""
        self._pending_id = 0
        self._leases: list[Lease] = []

    def release_on_close(self, lease: Lease) -> None:
        """Hold ``lease`` (:mod:`~shared_autonomy.store.lease`) until :meth:`close`."""
        self._leases.append(lease)

    def disconnect(self) -> None:
        """Close the connections (the next use opens new ones), keeping the leases: before a
        fork, so that no connection crosses it."""
        self.engine.dispose()

    def close(self) -> None:
        """Close the connections, then release the leases the store holds."""
        self.engine.dispose()
        leases, self._leases = self._leases, []
        for lease in leases:
            lease.release()

    @contextmanager
    def session(self) -> Iterator[Session]:
        with Session(self.engine) as session, session.begin():
            yield session

    # ------------------------------------------------------------------ study, people, runs

    def open_study(self, record: StudyRecord) -> int:
        """The id of the study ``record`` describes, creating it if the database has none.

        Raises:
            ConfigError: the database holds a different study (other seed, layout, policy,
                experiments, participants, episodes or learning settings — the layout's
                contents are in the settings): resume with the same settings, or use another
                database.
        """
        with self.session() as s:
            existing = s.scalars(select(schema.Study)).first()
            if existing is None:
                study = schema.Study(**asdict(record))
                s.add(study)
                s.flush()
                return study.id
            _check_same(existing, record)
            return existing.id

    def check_study(self, record: StudyRecord) -> None:
        """:meth:`open_study`'s refusal of another study, without writing anything (a
        database opened to read: an older one is refused before it is upgraded)."""
        with self.session() as s:
            existing = s.scalars(select(schema.Study)).first()
            if existing is not None:
                _check_same(existing, record)

    def check_schema_version(self) -> None:
        """Refuse, without writing anything, a database of a newer schema than this version
        writes (read alone, before anything else of the study: a newer schema may have
        changed the rest).

        Raises:
            ConfigError: naming both versions.
        """
        table = self.engine.dialect.identifier_preparer.quote(schema.Study.__tablename__)
        with self.engine.connect() as connection:
            newest = connection.execute(text(f"SELECT max(schema_version) FROM {table}")).scalar()
        if newest is not None and int(newest) > schema.SCHEMA_VERSION:
            raise ConfigError(
                f"this study database was written by a newer shared-autonomy (schema version "
                f"{int(newest)}; this one writes {schema.SCHEMA_VERSION}): install the version "
                "that wrote it to resume it, or rerun the study into a new database (another "
                "--db)"
            )

    def check_resumable(self) -> None:
        """Refuse, without writing anything, a database whose unfinished runs would resume
        from an earlier version's pickled state
        (:data:`~shared_autonomy.store.checkpoint.PICKLED_STATE`): the study runner would
        bring its tables to today's first, and then refuse it.

        Raises:
            CheckpointError: as resuming from the pickle would.
        """
        from shared_autonomy.policy.archive import CheckpointError, is_pickle
        from shared_autonomy.store.checkpoint import PICKLED_STATE

        with self.session() as s:
            heads = s.scalars(
                select(func.substr(schema.Checkpoint.state, 1, 1))
                .join(schema.Episode, schema.Checkpoint.episode_id == schema.Episode.id)
                .join(schema.Run, schema.Episode.run_id == schema.Run.id)
                .where(schema.Run.status != "done")
            )
            if any(is_pickle(bytes(head)) for head in heads if head is not None):
                raise CheckpointError(PICKLED_STATE)

    def participant(
        self, study_id: int, name: str, kind: str, seed: int, params: dict[str, Any]
    ) -> int:
        """The id of the study's participant ``name``, created on first call.

        Raises:
            ConfigError: the study has a participant of that name of the other kind (a real
                person's name and a simulated participant's are never one row).
        """

        def other_kind(found: Any) -> str | None:
            return None if found.kind == kind else name_taken(name, kind, str(found.kind))

        return self._id_of(
            schema.Participant,
            {"study_id": study_id, "name": name},
            {"kind": kind, "seed": seed, "params": params},
            refuse=other_kind,
        )

    def participant_kinds(self, study_id: int) -> dict[str, str]:
        """The study's participants' names, each with its kind (``simulated`` or ``human``)."""
        with self.session() as s:
            rows = s.execute(
                select(schema.Participant.name, schema.Participant.kind).where(
                    schema.Participant.study_id == study_id
                )
            ).all()
        return {str(name): str(kind) for name, kind in rows}

    def participant_rank(self, study_id: int, participant_id: int) -> int:
        """How many participants of the same kind joined the study before this one (its
        index in enrolment order: the row of a counterbalanced order it gets)."""
        with self.session() as s:
            kind = s.get_one(schema.Participant, participant_id).kind
            earlier = select(func.count()).where(
                schema.Participant.study_id == study_id,
                schema.Participant.kind == kind,
                schema.Participant.id < participant_id,
            )
            return int(s.scalar(earlier) or 0)

    def run(self, study_id: int, participant_id: int, experiment: str, position: int) -> int:
        """The id of the participant's run of ``experiment``, created on first call."""
        return self._id_of(
            schema.Run,
            {"participant_id": participant_id, "experiment": experiment},
            {"study_id": study_id, "position": position},
        )

    def _id_of(
        self,
        model: Any,
        key: dict[str, Any],
        values: dict[str, Any],
        refuse: Callable[[Any], str | None] | None = None,
    ) -> int:
        """The id of the row matching ``key``, inserting it with ``values`` if there is none;
        ``refuse`` gives the reason an existing row is not the one asked for (a
        :class:`ConfigError`), or ``None``."""
        with self.session() as s:
            found = s.scalars(select(model).filter_by(**key)).first()
            if found is not None:
                if refuse is not None and (reason := refuse(found)) is not None:
                    raise ConfigError(reason)
                return int(found.id)
            row = model(**key, **values)
            s.add(row)
            s.flush()
            return int(row.id)

    def run_status(self, run_id: int) -> str:
        with self.session() as s:
            return str(s.get_one(schema.Run, run_id).status)

    def finish_run(self, run_id: int) -> None:
        with self.session() as s:
            s.execute(
                update(schema.Run)
                .where(schema.Run.id == run_id)
                .values(status="done", finished_at=datetime.now(UTC))
            )

    # ------------------------------------------------------------------ episodes and steps

    def discard_incomplete(self, run_id: int) -> int:
        """Delete the run's half-written episodes (and their steps); return how many."""
        with self.session() as s:
            ids = s.scalars(
                select(schema.Episode.id).where(
                    schema.Episode.run_id == run_id, schema.Episode.status != "complete"
                )
            ).all()
            if ids:
                s.execute(delete(schema.Step).where(schema.Step.episode_id.in_(ids)))
                s.execute(delete(schema.Episode).where(schema.Episode.id.in_(ids)))
            s.execute(update(schema.Run).where(schema.Run.id == run_id).values(status="running"))
            return len(ids)

    def discard_episode(self, episode_id: int) -> None:
        """Delete one half-written episode and its steps (the experimenter replays it); a
        complete episode is never deleted."""
        if self._pending.pop(episode_id, None) is not None:
            return
        with self.session() as s:
            row = s.get(schema.Episode, episode_id)
            if row is None:
                return
            if row.status == "complete":
                raise ValueError(f"episode {episode_id} is complete: it is kept")
            s.execute(delete(schema.Step).where(schema.Step.episode_id == episode_id))
            s.execute(delete(schema.Episode).where(schema.Episode.id == episode_id))

    def incomplete_lh_steps(self, run_id: int) -> list[int]:
        """LH steps of the run's half-written episodes (what resuming deletes and replays)."""
        with self.session() as s:
            return list(
                s.scalars(
                    select(schema.Episode.lh_step)
                    .where(schema.Episode.run_id == run_id, schema.Episode.status != "complete")
                    .order_by(schema.Episode.lh_step)
                ).all()
            )

    def completed_lh_steps(self, run_id: int) -> list[int]:
        with self.session() as s:
            return list(
                s.scalars(
                    select(schema.Episode.lh_step)
                    .where(schema.Episode.run_id == run_id, schema.Episode.status == "complete")
                    .order_by(schema.Episode.lh_step)
                ).all()
            )

    def begin_episode(self, run_id: int, lh_step: int, seed: int, deferred: bool = False) -> int:
        """The id of the episode's ``running`` row, committed now (steps are then added as
        they happen, :meth:`add_steps`). ``deferred`` (an episode written whole, as a
        simulated participant's is) inserts nothing: the id is a placeholder (negative) and
        :meth:`finish_episode` inserts the complete row with everything else, in one
        transaction; a crash mid-episode then leaves nothing to discard."""
        row = {"run_id": run_id, "lh_step": lh_step, "seed": seed, "started_at": schema.now()}
        if deferred:
            self._pending_id -= 1
            self._pending[self._pending_id] = row
            return self._pending_id
        with self.engine.begin() as connection:  # Core, not the ORM: once per episode
            return _insert_episode(connection, row)

    def add_steps(
        self,
        episode_id: int,
        transitions: Sequence[Transition],
        timings: Sequence[PromptTime | None] | None = None,
    ) -> None:
        """Insert one protocol step's records (with their prompts' times, a real
        participant's) and commit them."""
        if episode_id in self._pending:
            raise ValueError(
                f"episode {episode_id} was begun deferred: its steps go to finish_episode"
            )
        if transitions:
            with self.engine.begin() as connection:
                insert_steps(connection, episode_id, transitions, timings)

    def finish_episode(
        self,
        episode_id: int,
        metrics: EpisodeMetrics,
        update_stats: dict[str, Any] | None,
        checkpoint: tuple[str, bytes, bytes] | None,
        steps: Sequence[Transition] = (),
    ) -> None:
        """Metrics, update statistics and checkpoint of an episode, in one transaction, with
        ``steps`` (the episode's records, when they were not committed step by step) and, for
        an episode begun ``deferred``, its ``episode`` row. ``checkpoint`` is ``(sha256,
        policy, state)``, as :meth:`RunState.checkpoint
        <shared_autonomy.store.checkpoint.RunState.checkpoint>` gives it (``None``: none)."""
        self.finish_episodes(
            [FinishedEpisode(episode_id, metrics, update_stats, steps)], checkpoint
        )

    def finish_episodes(
        self,
        episodes: Sequence[FinishedEpisode],
        checkpoint: tuple[str, bytes, bytes] | None,
    ) -> None:
        """Several episodes of a run (begun ``deferred``, or running), in one transaction,
        ``checkpoint`` stored with the last of them: a run written whole at its end (``--steps
        none``) is then all there or not at all, and resumes from its last checkpoint."""
        # SQLAlchemy Core on one connection, statements compiled once: the ORM's unit of work
        # cost more than the SQL itself (issue 17).
        ids = []
        with self.engine.begin() as connection:
            for episode in episodes:
                ids.append(self._finish(connection, episode))
            if checkpoint is not None and ids:
                sha, policy_bytes, state = checkpoint
                connection.execute(
                    insert(schema.Checkpoint),
                    {"episode_id": ids[-1], "sha256": sha, "policy": policy_bytes, "state": state},
                )
        for episode in episodes:
            self._pending.pop(episode.episode_id, None)

    def _finish(self, connection: Connection, episode: FinishedEpisode) -> int:
        finished = {"status": "complete", "finished_at": datetime.now(UTC), **vars(episode.metrics)}
        episode_id, pending = episode.episode_id, self._pending.get(episode.episode_id)
        if pending is None:
            connection.execute(FINISH_EPISODE, {"episode_key": episode_id, **finished})
        else:
            episode_id = _insert_episode(connection, pending | finished)
        if episode.steps:
            insert_steps(connection, episode_id, episode.steps)
        if episode.update_stats is not None:
            connection.execute(insert(schema.Update), update_row(episode_id, episode.update_stats))
        return episode_id

    def last_state(self, run_id: int) -> tuple[int, bytes, bytes] | None:
        """``(lh_step, state, policy)`` of the run's last complete episode with a checkpoint
        (every episode has one, but with ``--steps none`` only a run's last), or ``None``; the
        stored bytes, read by :meth:`RunState.from_bytes(state, policy=policy)
        <shared_autonomy.store.checkpoint.RunState.from_bytes>` (which refuses a pickle)."""
        with self.session() as s:
            row = s.execute(
                select(schema.Episode.lh_step, schema.Checkpoint.state, schema.Checkpoint.policy)
                .join(schema.Checkpoint, schema.Checkpoint.episode_id == schema.Episode.id)
                .where(schema.Episode.run_id == run_id, schema.Episode.status == "complete")
                .order_by(schema.Episode.lh_step.desc())
                .limit(1)
            ).first()
        if row is None:
            return None
        return int(row[0]), bytes(row[1]), bytes(row[2])

    def add_questionnaire(
        self,
        run_id: int,
        scores: dict[int, int],
        synthetic: bool,
        tlx: Mapping[str, int] | None = None,
        comment: str | None = None,
    ) -> None:
        """The run's Table-3 answers and, from a real participant, the NASA-TLX and the
        comment, in one transaction (answers stored before for the run are replaced)."""
        with self.session() as s:
            for table in (schema.Questionnaire, schema.Workload, schema.Comment):
                s.execute(delete(table).where(table.run_id == run_id))
            s.execute(
                insert(schema.Questionnaire),
                [
                    {"run_id": run_id, "item": item, "score": score, "synthetic": synthetic}
                    for item, score in sorted(scores.items())
                ],
            )
            if tlx:
                rows = [{"run_id": run_id, "scale": k, "score": int(v)} for k, v in tlx.items()]
                s.execute(insert(schema.Workload), rows)
            if comment is not None:
                s.execute(insert(schema.Comment), {"run_id": run_id, "text": comment})

    def counts(self) -> dict[str, int]:
        """Rows per table (for checks and progress)."""
        tables = {
            "study": schema.Study,
            "participant": schema.Participant,
            "run": schema.Run,
            "episode": schema.Episode,
            "step": schema.Step,
            "update": schema.Update,
            "checkpoint": schema.Checkpoint,
            "questionnaire": schema.Questionnaire,
        }
        with self.session() as s:
            return {
                name: int(s.scalar(select(func.count()).select_from(table)) or 0)
                for name, table in tables.items()
            }


def _insert_episode(connection: Connection, row: dict[str, Any]) -> int:
    key = connection.execute(insert(schema.Episode), row).inserted_primary_key
    if key is None:
        raise RuntimeError(f"the database gave no id for the episode {row}")
    return int(key[0])


def _canonical(value: Any) -> str:
    """A value as stored JSON would give it back (tuples as lists, keys sorted)."""
    return json.dumps(value, sort_keys=True, default=str)


def _first_difference(stored: Any, wanted: Any, path: str = "") -> str:
    """Where two settings trees first differ, as ``key.sub = old, not new``."""
    if isinstance(stored, dict) and isinstance(wanted, dict):
        for key in sorted(set(stored) | set(wanted)):
            a, b = stored.get(key), wanted.get(key)
            if _canonical(a) != _canonical(b):
                return _first_difference(a, b, f"{path}.{key}" if path else str(key))
    return f"{{{path}: {stored!r}}}, not {{{path}: {wanted!r}}}"


def _check_same(existing: Any, record: StudyRecord) -> None:
    """Refuse ``record`` unless it is the stored study ``existing`` (naming the first field
    that differs)."""
    wanted = asdict(record)
    stored = {k: getattr(existing, k) for k in wanted}
    settings = stored["settings"]
    if isinstance(settings, dict) and "steps" not in settings:  # before --steps was kept
        wanted["settings"] = {k: v for k, v in wanted["settings"].items() if k != "steps"}
    for key, value in wanted.items():
        if _canonical(stored[key]) != _canonical(value):
            shown = (
                _first_difference(stored[key], value)
                if key == "settings"
                else f"{stored[key]!r}, not {value!r}"
            )
            raise ConfigError(
                f"the database already holds study {existing.name!r} with {key} = "
                f"{shown}: rerun with the same settings to resume it, or give another --db"
            )


def name_taken(name: str, kind: str, held: str) -> str:
    """Why participant ``name`` of ``kind`` cannot join a study where ``name`` is ``held``'s."""
    if kind == "human":
        return (
            f"participant {name!r} is a simulated participant of this study (its runs are the "
            "simulator's): give the real person another name, e.g. --participant H01"
        )
    return (
        f"the study's simulated participant {name!r} would share its name with a real person "
        f"of this database (kind {held!r}), and the simulator would play that person's runs: "
        "run the simulated study into another --db (or name the real participants other than "
        "P01, P02, …)"
    )
