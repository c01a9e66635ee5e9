"""The study runner: every participant runs every experiment, fine-tuning as it goes (§6).

A *run* is one participant in one experiment: ``N_s`` episodes (LH steps 0..N_s−1, step 0
the warm-up), always starting from the base policy, with a long-horizon update after each
episode where the experiment enables LHFT, and the synthetic questionnaire at the end.
Runs are independent, so they go serially, to a local process pool (``workers > 1``) or to
Ray tasks (``backend="ray"``), all writing to the same database.

Every random draw derives from ``(study seed, participant, experiment, episode)``
(:func:`derive_seed`), and a run continues from the checkpoint of its last complete
episode (policy, shared PPO and buffer, stored as data by
:class:`~shared_autonomy.store.checkpoint.RunState`), so rerunning the same command on the
same database after a crash ends with the same metrics, updates and checkpoints as an
uninterrupted run; a half-written episode is deleted and replayed. With ``steps="none"`` a
run is stored whole when it ends (one checkpoint, after its last episode), so an unfinished run
is replayed from its start.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path

from sqlalchemy.exc import SQLAlchemyError

from shared_autonomy.env.encoding import get_encoder
from shared_autonomy.env.layout import load_layout
from shared_autonomy.env.world import WorldTables
from shared_autonomy.errors import ConfigError, StudyIncomplete
from shared_autonomy.operators.population import draw_population
from shared_autonomy.policy.shipped import resolve_policy as resolve_policy
from shared_autonomy.policy.shipped import ships_base_policy as ships_base_policy
from shared_autonomy.policy.shipped import trained_base_policy as trained_base_policy
from shared_autonomy.policy.shipped import with_base_policy as with_base_policy
from shared_autonomy.store.database import StudyRecord, StudyStore, name_taken
from shared_autonomy.store.lease import Lease, hold_study
from shared_autonomy.store.url import absolute_url, database_url
from shared_autonomy.study import executors
from shared_autonomy.study.config import StudyConfig
from shared_autonomy.study.executors import Progress
from shared_autonomy.study.procedure import PRACTICE, experiment_order
from shared_autonomy.study.run import RunSpec, RunSummary, execute_run, metrics_of
from shared_autonomy.study.seeding import HUMAN_KEY_BASE, HumanParticipant, derive_seed, human_key

STEP_RECORDS = ("all", "none")
"""What ``--steps`` may say: store every protocol step's records, or none of them."""


@dataclass(frozen=True)
class StudyOutcome:
    db: str
    study_id: int
    runs: list[RunSummary]
    wall_s: float


def _open_study(
    config: StudyConfig,
    db: str | Path,
    record_steps: bool = True,
    exclusive: bool = False,
    every_run: bool = True,
) -> tuple[StudyStore, int, int]:
    """Open (or create) the study ``config`` describes; return its store, id, object count.

    What ``--steps`` says is stored with the settings, so that a study is resumed storing
    what it began storing: resumed the other way, some participants' runs would hold every
    step and others none (a database written before this was kept resumes either way).
    ``exclusive``: the study runner's lease (:func:`~shared_autonomy.store.lease.hold_study`)
    is taken before the database is opened to write, and held until the store is closed."""
    policy, policy_name = resolve_policy(config)
    layout = load_layout(config.layout)
    width = get_encoder(policy.encoder_name).size(WorldTables.of(layout))
    if policy.obs_dim != width:
        raise ConfigError(
            f"--policy {policy_name!r} reads observations of width {policy.obs_dim} (layout "
            f"{policy.layout_name!r}, encoder {policy.encoder_name!r}); layout {layout.name!r} "
            f"gives {width}: pass a policy trained on this layout, or 'base'"
        )
    record = StudyRecord(
        name=config.name,
        seed=config.seed,
        layout=layout.name,
        policy=policy_name,
        policy_sha256=policy.weights_sha256(),
        experiments=list(config.experiments),
        participants=config.participants,
        episodes=config.episodes,
        settings={**config.settings(), "steps": "all" if record_steps else "none"},
    )
    database_url(db)  # the --db checks (and its folder made) before the lease beside it
    _refuse_another_study(db, record, every_run)
    lease = hold_study(db) if exclusive else Lease()
    try:
        store = StudyStore(db)
    except BaseException:
        lease.release()
        raise
    store.release_on_close(lease)
    try:
        study_id = store.open_study(record)
    except BaseException:
        store.close()
        raise
    return store, study_id, len(layout.objects)


def _refuse_another_study(db: str | Path, record: StudyRecord, every_run: bool = True) -> None:
    """Refuse, before the database is opened to write (opening it so brings an older
    database's tables to today's, and a refused command changed nothing else): a database of
    a newer schema, a study of other settings, and with ``every_run`` (the study runner, which
    resumes every unfinished run; not a person joining at the console) unfinished runs that
    would resume from an earlier version's pickled state. A database this cannot read (new,
    empty, of another program, or too old to hold today's study columns) is left to the
    writer's own checks and messages."""
    if "://" not in str(db) and not Path(db).expanduser().is_file():
        return
    try:  # the caller ran the --db checks (read-only, another program's file) already
        reader = StudyStore(db, create=False)
    except ConfigError:
        return
    try:
        reader.check_schema_version()  # first: a newer schema may have changed the rest
        reader.check_study(record)
        if every_run:
            reader.check_resumable()
    except SQLAlchemyError:
        return
    finally:
        reader.close()


def prepare_study(
    config: StudyConfig, db: str | Path, record_steps: bool = True, exclusive: bool = False
) -> tuple[StudyStore, int, list[RunSpec]]:
    """Create (or find) the study, its participants and runs; return the runs to execute
    (``record_steps=False``: they store no per-step records). ``exclusive``: refused while
    another holds the study runner's lease on ``db``, which the store then holds until it is
    closed (what :func:`run_study` does: two runners would play every run twice)."""
    config = with_base_policy(config)
    store, study_id, n_objects = _open_study(config, db, record_steps, exclusive)
    people = draw_population(
        config.participants, n_objects, seed=config.seed, config=config.population
    )
    held = store.participant_kinds(study_id)
    for person in people:
        if held.get(person.name, "simulated") != "simulated":
            store.close()
            raise ConfigError(name_taken(person.name, "simulated", held[person.name]))
    # What the workers are handed: absolute paths (a Ray task may run in another folder).
    portable, url = config.with_absolute_files(), absolute_url(db)
    specs = []
    for p_index, person in enumerate(people):
        params = {
            k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(person.params).items()
        }
        participant_id = store.participant(study_id, person.name, "simulated", person.seed, params)
        order = experiment_order(config.experiments, p_index, config.procedure.order)
        for position, experiment in enumerate(order):
            e_index = config.experiments.index(experiment)  # seeds follow the experiment
            run_id = store.run(study_id, participant_id, experiment, position)
            specs.append(
                RunSpec(
                    db=url,
                    run_id=run_id,
                    participant=person,
                    participant_index=p_index,
                    experiment=experiment,
                    experiment_index=e_index,
                    config=portable,
                    record_steps=record_steps,
                )
            )
    return store, study_id, specs


def prepare_human(
    config: StudyConfig, db: str | Path, name: str
) -> tuple[StudyStore, int, list[RunSpec]]:
    """Add a real person to the study (``kind = "human"``); return their runs, in order.

    The person's runs go through the same runner, protocol, updates and tables as a
    simulated participant's; only the operator (the console) and the questionnaire
    (answered, not synthetic) differ. Calling it again with the same name finds the same
    participant and runs, so :func:`execute_run` resumes them.
    """
    text = name.strip()
    if not text or len(text) > 100:
        raise ConfigError(f"--participant {name!r} must be a name of 1 to 100 characters, e.g. H01")
    config = with_base_policy(config)
    store, study_id, _ = _open_study(config, db, every_run=False)  # resumes only their runs
    key = human_key(text)
    person = HumanParticipant(text, key)
    try:
        participant_id = store.participant(study_id, text, "human", (key - HUMAN_KEY_BASE) >> 1, {})
    except ConfigError:
        store.close()
        raise
    rank = store.participant_rank(study_id, participant_id)  # enrolment order among people
    order = experiment_order(config.experiments, rank, config.procedure.order)
    practice = []
    if config.procedure.practice:
        practice = [
            RunSpec(
                db=str(db),
                run_id=store.run(study_id, participant_id, PRACTICE, -1),
                participant=person,
                participant_index=key,
                experiment=PRACTICE,
                experiment_index=len(config.experiments),  # seeds apart from every experiment
                config=config,
                practice=config.procedure.practice_experiment,
            )
        ]
    specs = practice + [
        RunSpec(
            db=str(db),
            run_id=store.run(study_id, participant_id, experiment, position),
            participant=person,
            participant_index=key,
            experiment=experiment,
            experiment_index=config.experiments.index(experiment),
            config=config,
        )
        for position, experiment in enumerate(order)
    ]
    return store, study_id, specs


def run_study(
    config: StudyConfig,
    db: str | Path,
    workers: int = 1,
    backend: str = "process",
    ray_address: str | None = None,
    progress: Progress | None = None,
    steps: str = "all",
) -> StudyOutcome:
    """Run every run of the study (resuming what the database already holds).

    Args:
        workers: runs at once; 1 runs them one after the other in this process, N on this
            process and N − 1 spawned ones (which this one does not wait for to start).
        backend: ``process`` (a local process pool) or ``ray`` (Ray tasks; ``ray_address``
            joins a cluster, default a local Ray with ``workers`` CPUs).
        progress: called with the store, the runs and a ``done()`` probe; it may poll the
            database to draw progress bars (see :mod:`shared_autonomy.cli.study`).
        steps: ``all`` stores every protocol step's records and every episode's checkpoint;
            ``none`` only the episodes' metrics and updates, and each run's last checkpoint
            (the analysis's tests need nothing more; the SHFT figure and the step export are
            then empty; a run is then stored whole when it ends, and an interrupted one is
            replayed from its start).
    """
    executors.check_engine(workers, backend)
    if steps not in STEP_RECORDS:
        raise ConfigError(f"--steps {steps!r} must be one of {', '.join(STEP_RECORDS)}")
    start = time.perf_counter()
    store, study_id, specs = prepare_study(config, db, steps == "all", exclusive=True)
    summaries: list[RunSummary] = []
    try:
        if backend == "ray":
            summaries = executors.run_ray(specs, workers, ray_address, store, progress)
        elif workers == 1:
            summaries = executors.run_serial(specs, store, progress)
        else:
            summaries = executors.run_pool(specs, workers, store, progress)
    finally:
        store.close()
    if len(summaries) != len(specs):
        raise StudyIncomplete("the study stopped before every run finished; rerun to resume it")
    order = {spec.run_id: i for i, spec in enumerate(specs)}
    summaries.sort(key=lambda s: order[s.run_id])
    return StudyOutcome(str(db), study_id, summaries, time.perf_counter() - start)


__all__ = [
    "HUMAN_KEY_BASE",
    "STEP_RECORDS",
    "HumanParticipant",
    "Progress",
    "RunSpec",
    "RunSummary",
    "StudyOutcome",
    "derive_seed",
    "execute_run",
    "human_key",
    "metrics_of",
    "prepare_human",
    "prepare_study",
    "resolve_policy",
    "run_study",
    "ships_base_policy",
    "trained_base_policy",
    "with_base_policy",
]
