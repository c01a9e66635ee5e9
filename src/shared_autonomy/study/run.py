"""One run: a participant in one experiment, ``N_s`` episodes with a long-horizon update after
each where the experiment learns, resumed from its last complete episode, then the
questionnaire."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace

import numpy as np

from shared_autonomy.arbitration import learned_of, make_arbitration, restore_learned
from shared_autonomy.buffer import SharedRolloutBuffer
from shared_autonomy.channels import ExperimentConfig, get_experiment
from shared_autonomy.env.feller_buncher import FellerBuncherEnv
from shared_autonomy.env.layout import load_layout
from shared_autonomy.errors import ConfigError
from shared_autonomy.operators.base import EpisodeInterrupted, Operator
from shared_autonomy.operators.population import Participant
from shared_autonomy.policy.shipped import resolve_policy
from shared_autonomy.robot import RobotBackend, make_backend
from shared_autonomy.session import EpisodeResult, Session
from shared_autonomy.sppo import SharedPPO
from shared_autonomy.store.checkpoint import RunState
from shared_autonomy.store.database import EpisodeMetrics, FinishedEpisode, StudyStore
from shared_autonomy.study.config import StudyConfig
from shared_autonomy.study.questionnaire import (
    ITEMS,
    SCALE,
    STYLE_SD,
    Experience,
    synthetic_answers,
)
from shared_autonomy.study.seeding import HumanParticipant, derive_seed
from shared_autonomy.study.workload import Answers, check_comment, check_tlx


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
    record_steps: bool = True
    """Store every protocol step's records (``False``: only the episodes' metrics, updates
    and checkpoints, what a power analysis needs; ``--steps none``)."""
    practice: str | None = None
    """For a practice block (``experiment`` is then ``practice``): the experiment whose
    channels it uses; ``None`` for an experiment of the study."""

    @property
    def protocol(self) -> str:
        """The experiment whose channels, rewards and fine-tunings the run uses."""
        return self.practice or self.experiment

    @property
    def episodes(self) -> int:
        """Episodes of the run: ``N_s``, or the practice block's."""
        return self.config.procedure.practice if self.practice else self.config.episodes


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
        n_executed=result.n_executed,
        n_positive=result.n_positive,
        n_negative=result.n_negative,
        n_overrides=result.n_overrides,
        n_direct=result.n_direct,
        n_shown=result.n_shown,
        satisfaction=result.satisfaction,
        override_rate=result.override_rate,
        satisfaction_per_length=result.satisfaction_per_length,
        override_rate_per_length=result.override_rate_per_length,
        task_return=result.task_return,
        elapsed_s=result.elapsed,
    )


def execute_run(
    spec: RunSpec,
    on_episode: Callable[[int], None] | None = None,
    operator: Operator | None = None,
    questionnaire: Callable[[RunSpec], Mapping[int, int] | Answers] | None = None,
    backend: RobotBackend | None = None,
    store: StudyStore | None = None,
) -> RunSummary:
    """Run (or resume) one participant × experiment, writing every step to the database.

    A run without step records (``spec.record_steps`` False, a simulated participant) is
    stored whole when its last episode ends, in one transaction, with one checkpoint (the
    state after that episode): interrupted, it replays from its start to the same figures (a
    study is resumed with the ``--steps`` it began with; in a database written before that was
    kept, from the last checkpoint an earlier ``--steps all`` left).

    Args:
        on_episode: called with the LH step after each episode is stored (played, for a
            run stored whole).
        operator: who answers the prompts; default the simulated participant's operator.
            The console passes its :class:`~shared_autonomy.console.WebOperator`.
        questionnaire: asks the Table-3 items after the last episode and returns scores
            1..7 per item, stored as real answers (``synthetic = False``), or
            :class:`~shared_autonomy.study.workload.Answers` with the NASA-TLX and a comment
            too; default the synthetic answers of a simulated participant.
        backend: the robot that executes every decision; default the study's ``robot``
            (:func:`~shared_autonomy.robot.make_backend`). ``serve --transport ros`` passes
            its :class:`~shared_autonomy.ros.backend.RosBackend`.
        store: the open database of ``spec.db`` to write to, left open (the serial executor
            passes its own); default: opened here and closed at the end.
    """
    import torch

    torch.set_num_threads(1)
    config = spec.config
    owned = store is None
    store = StudyStore(spec.db) if store is None else store
    try:
        if store.run_status(spec.run_id) == "done":
            return RunSummary(spec.run_id, spec.participant.name, spec.experiment, 0, 0, None)
        keys = (config.seed, spec.participant_index, spec.experiment_index)
        resumed, start = _start_state(store, spec)
        first = 0 if resumed is None else resumed + 1
        experiment = get_experiment(spec.protocol)
        per_step = operator is not None  # the console's operator: a person, commit as they go
        timed = isinstance(spec.participant, HumanParticipant)  # decision times are a person's
        if operator is None:
            operator = spec.participant.operator()
        session = _session(config, experiment, start, operator, backend)
        # Only once the run can go on: a resume refused above keeps its half-written episode.
        replayed = store.discard_incomplete(spec.run_id)
        learns = config.lhft and experiment.lhft
        # A simulated run without step records (``--steps none``, a power replicate) is
        # written whole at its end, with only its last checkpoint: per-episode checkpoints
        # were most of such an episode's storage cost, and a crash costs the run's replay.
        whole_run = not per_step and not spec.record_steps
        played: list[FinishedEpisode] = []
        for lh_step in range(first, spec.episodes):
            seed = derive_seed(*keys, lh_step, "episode")
            finished = _run_episode(
                store, spec.run_id, lh_step, seed, session, start, learns, per_step,
                spec.record_steps, timed,
            )  # fmt: skip
            if whole_run:
                played.append(finished)
            else:
                store.finish_episode(
                    finished.episode_id, finished.metrics, finished.update_stats,
                    start.checkpoint(), finished.steps,
                )  # fmt: skip
            if on_episode is not None:
                on_episode(lh_step)
        if played:
            store.finish_episodes(played, start.checkpoint())
        if spec.practice:
            pass  # a practice block asks no questionnaire
        elif questionnaire is None:
            _questionnaire(store, spec)
        else:
            answers = questionnaire(spec)
            if isinstance(answers, Answers):
                answers, scores = _checked_answers(answers), _checked_scores(answers.scores)
                store.add_questionnaire(spec.run_id, scores, False, answers.tlx, answers.comment)
            else:
                store.add_questionnaire(spec.run_id, _checked_scores(answers), False)
        store.finish_run(spec.run_id)
        return RunSummary(
            spec.run_id,
            spec.participant.name,
            spec.experiment,
            spec.episodes - first,
            replayed,
            resumed,
        )
    finally:
        if owned:
            store.close()


def _session(
    config: StudyConfig,
    experiment: ExperimentConfig,
    start: RunState,
    operator: Operator,
    backend: RobotBackend | None = None,
) -> Session:
    """The per-step protocol of a run: its world, policy, operator, robot and arbitration."""
    policy = start.policy
    env = FellerBuncherEnv(layout=config.layout, encoder=policy.encoder_name)
    method = experiment.method
    arbitration = make_arbitration(method, env.layout, **config.arbitration.get(method, {}))
    restore_learned(arbitration, start.learned)  # a resumed run continues what it learned
    return Session(
        env,
        policy,
        operator,
        experiment,
        inference=config.inference,
        backend=backend if backend is not None else make_backend(config.robot, env.layout),
        arbitration=arbitration,
    )


def _run_episode(
    store: StudyStore,
    run_id: int,
    lh_step: int,
    seed: int,
    session: Session,
    state: RunState,
    learns: bool,
    per_step: bool,
    record_steps: bool = True,
    timed: bool = False,
) -> FinishedEpisode:
    """One LH step: the episode, then the long-horizon update (where ``learns``); returns
    what to store of it, which the caller stores with the checkpoint of ``state`` in one
    transaction. With ``per_step`` (a real person at the console) every protocol step is
    committed as it happens; a simulated participant's episode is deterministic given its
    seeds, so the episode's row, its steps, metrics, update and checkpoint go in together, in
    one transaction at its end (``begin_episode(deferred=True)``): a crash mid-episode leaves
    nothing of it, and the resumed run replays it. Without ``record_steps`` a simulated
    episode's steps are not stored at all (and its run is stored whole, see
    :func:`execute_run`). With ``timed`` (a real participant) each step's prompt times are
    stored with it. When the operator interrupts the episode
    (:class:`~shared_autonomy.operators.base.EpisodeInterrupted`, the experimenter's
    dashboard), a replay discards what was recorded of it and plays it again with the same
    seed; an end keeps it up to its last executed step, marked ``ended_by``."""
    policy, sppo, buffer = state.policy, state.sppo, state.buffer
    learned = learned_of(session.arbitration)
    while True:
        episode_id = store.begin_episode(run_id, lh_step, seed, deferred=not per_step)
        session.reset(seed=seed, lh_step=lh_step)
        ended_by = None
        try:
            while not session.done:
                records = session.step()
                if per_step:
                    store.add_steps(episode_id, records, session.last_timings if timed else None)
            result = session.result()
            session.operator.end_episode(result.success)  # a replay asked at the last move
        except EpisodeInterrupted as interrupted:
            if interrupted.kind == "replay":  # nothing of it is kept: play it again
                store.discard_episode(episode_id)
                restore_learned(session.arbitration, learned)
                continue
            session.stop()
            ended_by = "experimenter"
            result = session.result()
            session.operator.end_episode(result.success)
        break
    stats = sppo.update(policy, buffer, result.transitions).as_dict() if learns else None
    state.learned = learned_of(session.arbitration)
    steps = () if per_step or not record_steps else result.transitions
    metrics = replace(metrics_of(result), ended_by=ended_by)
    return FinishedEpisode(episode_id, metrics, stats, steps)


def _start_state(store: StudyStore, spec: RunSpec) -> tuple[int | None, RunState]:
    """The LH step the run resumes after (``None``: a fresh start) and its state then."""
    saved = store.last_state(spec.run_id)
    if saved is not None:
        lh_step, state, policy_file = saved
        what = f"the resume state of run {spec.run_id}"
        return lh_step, RunState.from_bytes(state, what, policy=policy_file)
    config = spec.config
    keys = (config.seed, spec.participant_index, spec.experiment_index)
    policy, _ = resolve_policy(config)
    sppo = SharedPPO(replace(config.sppo, seed=derive_seed(*keys, 0, "sppo")))
    return None, RunState(policy, sppo, SharedRolloutBuffer(config.buffer))


def _checked_answers(answers: Answers) -> Answers:
    """Real answers' NASA-TLX and comment, checked (the Table-3 scores by their own check)."""
    if answers.tlx is not None and (reason := check_tlx(answers.tlx)) is not None:
        raise ConfigError(reason)
    if answers.comment is not None and (reason := check_comment(answers.comment)) is not None:
        raise ConfigError(reason)
    return answers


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
                episode.lh_step, episode.satisfaction, episode.override_rate, episode.n_direct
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
