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
uninterrupted run; a half-written episode is deleted and replayed.
"""

from __future__ import annotations

import time
import zlib
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor, as_completed
from dataclasses import asdict, dataclass, replace
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from shared_autonomy.buffer import SharedRolloutBuffer
from shared_autonomy.channels import get_experiment
from shared_autonomy.env.encoding import get_encoder
from shared_autonomy.env.feller_buncher import FellerBuncherEnv
from shared_autonomy.env.layout import load_layout
from shared_autonomy.env.world import WorldTables
from shared_autonomy.errors import ConfigError, DependencyNotInstalled, StudyIncomplete
from shared_autonomy.operators.base import Operator
from shared_autonomy.operators.population import Participant, draw_population

# The shipped-policy logic lives in policy.shipped; callers still import it from here.
from shared_autonomy.policy.shipped import resolve_policy as resolve_policy
from shared_autonomy.policy.shipped import ships_base_policy as ships_base_policy
from shared_autonomy.policy.shipped import trained_base_policy as trained_base_policy
from shared_autonomy.policy.shipped import with_base_policy as with_base_policy
from shared_autonomy.robot import make_backend
from shared_autonomy.session import EpisodeResult, Session
from shared_autonomy.sppo import SharedPPO
from shared_autonomy.store.checkpoint import RunState
from shared_autonomy.store.database import EpisodeMetrics, StudyRecord, StudyStore
from shared_autonomy.study.config import StudyConfig
from shared_autonomy.study.questionnaire import (
    ITEMS,
    SCALE,
    STYLE_SD,
    Experience,
    synthetic_answers,
)

_PURPOSES = {"episode": 0, "sppo": 1, "questionnaire": 2, "bias": 3}


def derive_seed(
    study_seed: int, participant: int, experiment: int, episode: int, purpose: str
) -> int:
    """A 31-bit seed for one draw, from the study seed and where the draw happens."""
    sequence = np.random.SeedSequence(
        [study_seed, participant, experiment, episode, _PURPOSES[purpose]]
    )
    return int(sequence.generate_state(1, dtype=np.uint32)[0] >> 1)


#: Participant keys of human participants start here, above any simulated index.
HUMAN_KEY_BASE = 1 << 32


@dataclass(frozen=True)
class HumanParticipant:
    """A real person: their operator is the console (:mod:`shared_autonomy.console`)."""

    name: str
    key: int
    """Participant key the episode seeds derive from (:func:`human_key` of the name)."""

    def operator(self) -> Operator:
        raise ConfigError(
            f"participant {self.name!r} is a person: execute_run needs operator= (the console's "
            "WebOperator; `shared-autonomy serve` passes it)"
        )


def human_key(name: str) -> int:
    """The participant key of a human participant: stable per name, apart from simulated ones.

    >>> human_key("H01") == human_key("H01") >= HUMAN_KEY_BASE
    True
    """
    return HUMAN_KEY_BASE + zlib.crc32(name.encode("utf-8"))


@dataclass(frozen=True)
class RunSpec:
    """Everything a worker needs to execute one run (picklable)."""

    db: str
    run_id: int
    participant: Participant | HumanParticipant
    participant_index: int
    experiment: str
    experiment_index: int
    config: StudyConfig


@dataclass(frozen=True)
class RunSummary:
    run_id: int
    participant: str
    experiment: str
    episodes: int
    replayed: int
    """Half-written episodes found at start, deleted and replayed."""
    resumed_from: int | None
    """LH step of the checkpoint the run continued from, if it was resumed."""


def metrics_of(result: EpisodeResult) -> EpisodeMetrics:
    return EpisodeMetrics(
        success=result.success,
        truncated=result.truncated,
        episode_length=result.length,
        executed=result.executed,
        positives=result.positives,
        negatives=result.negatives,
        overrides_count=result.overrides,
        direct_actions=result.direct_actions,
        shown=result.shown,
        satisfaction=result.satisfaction,
        overrides=result.override_rate,
        satisfaction_per_length=result.satisfaction_per_length,
        overrides_per_length=result.overrides_per_length,
        task_return=result.task_return,
        elapsed_s=result.elapsed,
    )


def execute_run(
    spec: RunSpec,
    on_episode: Callable[[int], None] | None = None,
    operator: Operator | None = None,
    questionnaire: Callable[[RunSpec], Mapping[int, int]] | None = None,
) -> RunSummary:
    """Run (or resume) one participant × experiment, writing every step to the database.

    Args:
        on_episode: called with the LH step after each episode is stored.
        operator: who answers the prompts; default the simulated participant's operator.
            The console passes its :class:`~shared_autonomy.console.WebOperator`.
        questionnaire: asks the Table-3 items after the last episode and returns scores
            1..7 per item, stored as real answers (``synthetic = False``); default the
            synthetic answers of a simulated participant.
    """
    import torch

    torch.set_num_threads(1)
    config = spec.config
    store = StudyStore(spec.db)
    try:
        if store.run_status(spec.run_id) == "done":
            return RunSummary(spec.run_id, spec.participant.name, spec.experiment, 0, 0, None)
        replayed = store.discard_incomplete(spec.run_id)
        keys = (config.seed, spec.participant_index, spec.experiment_index)
        resumed, start = _start_state(store, spec)
        first = 0 if resumed is None else resumed + 1
        policy, sppo, buffer = start.policy, start.sppo, start.buffer
        experiment = get_experiment(spec.experiment)
        env = FellerBuncherEnv(layout=config.layout, encoder=policy.encoder_name)
        if operator is None:
            operator = spec.participant.operator()
        backend = make_backend(config.robot, env.layout)
        session = Session(
            env, policy, operator, experiment, inference=config.inference, backend=backend
        )
        for lh_step in range(first, config.episodes):
            seed = derive_seed(*keys, lh_step, "episode")
            episode_id = store.begin_episode(spec.run_id, lh_step, seed)
            session.reset(seed=seed, episode=lh_step, lh_step=lh_step)
            while not session.done:
                store.add_steps(episode_id, session.step())
            result = session.result()
            operator.end_episode(result.success)
            stats = None
            if config.lhft and experiment.lhft:
                stats = sppo.update(policy, buffer, result.transitions).as_dict()
            state = RunState(policy, sppo, buffer).to_bytes()
            checkpoint = (policy.weights_sha256(), policy.to_bytes(), state)
            store.finish_episode(episode_id, metrics_of(result), stats, checkpoint)
            if on_episode is not None:
                on_episode(lh_step)
        if questionnaire is None:
            _questionnaire(store, spec)
        else:
            store.add_questionnaire(spec.run_id, _checked_scores(questionnaire(spec)), False)
        store.finish_run(spec.run_id)
        return RunSummary(
            spec.run_id,
            spec.participant.name,
            spec.experiment,
            config.episodes - first,
            replayed,
            resumed,
        )
    finally:
        store.close()


def _start_state(store: StudyStore, spec: RunSpec) -> tuple[int | None, RunState]:
    """The LH step the run resumes after (``None``: a fresh start) and its state then."""
    saved = store.last_state(spec.run_id)
    if saved is not None:
        return saved[0], RunState.from_bytes(saved[1], f"the resume state of run {spec.run_id}")
    config = spec.config
    keys = (config.seed, spec.participant_index, spec.experiment_index)
    policy, _ = resolve_policy(config)
    sppo = SharedPPO(replace(config.sppo, seed=derive_seed(*keys, 0, "sppo")))
    return None, RunState(policy, sppo, SharedRolloutBuffer(config.buffer))


def _checked_scores(scores: Mapping[int, int]) -> dict[int, int]:
    """Real answers: every Table-3 item once, each an integer on the 7-point scale."""
    low, high = SCALE
    if sorted(scores) != sorted(ITEMS):
        raise ConfigError(
            f"questionnaire answers name items {sorted(scores)}; answer items {sorted(ITEMS)}"
        )
    for item, score in scores.items():
        if isinstance(score, bool) or not isinstance(score, int) or not low <= score <= high:
            raise ConfigError(f"questionnaire item {item} = {score!r} must be {low}..{high}")
    return dict(scores)


def _questionnaire(store: StudyStore, spec: RunSpec) -> None:
    """The synthetic Table-3 answers, from what the person experienced after the warm-up."""
    from sqlalchemy import select

    from shared_autonomy.store import schema

    episode = schema.Episode
    with store.session() as s:
        rows = s.execute(
            select(
                episode.lh_step, episode.satisfaction, episode.overrides, episode.direct_actions
            ).where(episode.run_id == spec.run_id, episode.status == "complete")
        ).all()
    kept = [row[1:] for row in rows if row[0] >= 1] or [row[1:] for row in rows]
    plans = max(len(load_layout(spec.config.layout).objects), 1)
    experience = Experience(
        satisfaction=float(np.mean([k[0] for k in kept])),
        override_rate=float(np.mean([k[1] for k in kept])),
        steering=float(np.mean([min(1.0, (k[2] or 0) / plans) for k in kept])),
    )
    keys = (spec.config.seed, spec.participant_index, spec.experiment_index)
    rng = np.random.default_rng(derive_seed(*keys, 0, "questionnaire"))
    style_seed = derive_seed(spec.config.seed, spec.participant_index, 0, 0, "bias")
    style = float(np.random.default_rng(style_seed).normal(0.0, STYLE_SD))
    store.add_questionnaire(spec.run_id, synthetic_answers(experience, rng, style), synthetic=True)


# --------------------------------------------------------------------------- the study


@dataclass(frozen=True)
class StudyOutcome:
    db: str
    study_id: int
    runs: list[RunSummary]
    wall_s: float


def _open_study(config: StudyConfig, db: str | Path) -> tuple[StudyStore, int, int]:
    """Open (or create) the study ``config`` describes; return its store, id, object count."""
    policy, policy_name = resolve_policy(config)
    layout = load_layout(config.layout)
    width = get_encoder(policy.encoder_name).size(WorldTables.of(layout))
    if policy.obs_dim != width:
        raise ConfigError(
            f"--policy {policy_name!r} reads observations of width {policy.obs_dim} (layout "
            f"{policy.layout_name!r}, encoder {policy.encoder_name!r}); layout {layout.name!r} "
            f"gives {width}: pass a policy trained on this layout, or 'base'"
        )
    store = StudyStore(db)
    record = StudyRecord(
        name=config.name,
        seed=config.seed,
        layout=layout.name,
        policy=policy_name,
        policy_sha256=policy.weights_sha256(),
        experiments=list(config.experiments),
        participants=config.participants,
        episodes=config.episodes,
        settings=config.settings(),
    )
    try:
        study_id = store.open_study(record)
    except BaseException:
        store.close()
        raise
    return store, study_id, len(layout.objects)


def prepare_study(config: StudyConfig, db: str | Path) -> tuple[StudyStore, int, list[RunSpec]]:
    """Create (or find) the study, its participants and runs; return the runs to execute."""
    config = with_base_policy(config)
    store, study_id, n_objects = _open_study(config, db)
    people = draw_population(
        config.participants, n_objects, seed=config.seed, config=config.population
    )
    specs = []
    for p_index, person in enumerate(people):
        params = {
            k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(person.params).items()
        }
        participant_id = store.participant(study_id, person.name, "simulated", person.seed, params)
        for e_index, experiment in enumerate(config.experiments):
            run_id = store.run(study_id, participant_id, experiment, e_index)
            specs.append(
                RunSpec(
                    db=str(db),
                    run_id=run_id,
                    participant=person,
                    participant_index=p_index,
                    experiment=experiment,
                    experiment_index=e_index,
                    config=config,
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
    store, study_id, _ = _open_study(config, db)
    key = human_key(text)
    person = HumanParticipant(text, key)
    participant_id = store.participant(study_id, text, "human", (key - HUMAN_KEY_BASE) >> 1, {})
    specs = [
        RunSpec(
            db=str(db),
            run_id=store.run(study_id, participant_id, experiment, e_index),
            participant=person,
            participant_index=key,
            experiment=experiment,
            experiment_index=e_index,
            config=config,
        )
        for e_index, experiment in enumerate(config.experiments)
    ]
    return store, study_id, specs


def run_study(
    config: StudyConfig,
    db: str | Path,
    workers: int = 1,
    backend: str = "process",
    ray_address: str | None = None,
    progress: Callable[[StudyStore, Sequence[RunSpec], Callable[[], bool]], None] | None = None,
) -> StudyOutcome:
    """Run every run of the study (resuming what the database already holds).

    Args:
        workers: runs at once; 1 runs them one after the other in this process.
        backend: ``process`` (a local process pool) or ``ray`` (Ray tasks; ``ray_address``
            joins a cluster, default a local Ray with ``workers`` CPUs).
        progress: called with the store, the runs and a ``done()`` probe; it may poll the
            database to draw progress bars (see :mod:`shared_autonomy.cli.study`).
    """
    if workers < 1:
        raise ConfigError(f"--workers {workers} must be at least 1")
    if backend not in {"process", "ray"}:
        raise ConfigError(f"--backend {backend!r} must be 'process' or 'ray'")
    start = time.perf_counter()
    store, study_id, specs = prepare_study(config, db)
    summaries: list[RunSummary] = []
    try:
        if backend == "ray":
            summaries = _run_ray(specs, workers, ray_address, store, progress)
        elif workers == 1:
            summaries = _run_serial(specs, store, progress)
        else:
            summaries = _run_pool(specs, workers, store, progress)
    finally:
        store.close()
    if len(summaries) != len(specs):
        raise StudyIncomplete("the study stopped before every run finished; rerun to resume it")
    order = {spec.run_id: i for i, spec in enumerate(specs)}
    summaries.sort(key=lambda s: order[s.run_id])
    return StudyOutcome(str(db), study_id, summaries, time.perf_counter() - start)


def _run_serial(
    specs: Sequence[RunSpec],
    store: StudyStore,
    progress: Callable[[StudyStore, Sequence[RunSpec], Callable[[], bool]], None] | None,
) -> list[RunSummary]:
    if progress is None:
        return [execute_run(spec) for spec in specs]
    # Runs go in a thread so that the progress bars can poll the database meanwhile.
    with ThreadPoolExecutor(max_workers=1) as pool:
        future = pool.submit(lambda: [execute_run(spec) for spec in specs])
        progress(store, specs, future.done)
        return future.result()


def _run_pool(
    specs: Sequence[RunSpec],
    workers: int,
    store: StudyStore,
    progress: Callable[[StudyStore, Sequence[RunSpec], Callable[[], bool]], None] | None,
) -> list[RunSummary]:
    with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
        futures = [pool.submit(execute_run, spec) for spec in specs]
        if progress is not None:
            progress(store, specs, lambda: all(f.done() for f in futures))
        return [f.result() for f in as_completed(futures)]


def _run_ray(
    specs: Sequence[RunSpec],
    workers: int,
    address: str | None,
    store: StudyStore,
    progress: Callable[[StudyStore, Sequence[RunSpec], Callable[[], bool]], None] | None,
) -> list[RunSummary]:
    try:
        import ray
    except ModuleNotFoundError:
        raise DependencyNotInstalled("Ray", "ray", "needed by --backend ray") from None
    started = False
    if not ray.is_initialized():
        if address:
            ray.init(address=address, log_to_driver=False)
        else:
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
        started = True
    try:
        task = ray.remote(num_cpus=1)(execute_run)
        refs = [task.remote(spec) for spec in specs]
        if progress is not None:

            def finished() -> bool:
                ready, _ = ray.wait(refs, num_returns=len(refs), timeout=0)
                return len(ready) == len(refs)

            progress(store, specs, finished)
        return list(ray.get(refs))
    finally:
        if started:
            ray.shutdown()
