"""The per-step arbitration loop: Algorithm 2 inside Algorithm 1's episode loop.

One protocol step at state ``s`` (:meth:`Session.step`):

1. **Plan start** (the episode's first step and the step after each unload), when the
   experiment allows a direct action there (EXP-4, EXP-5): the operator may give ``aH``. It
   enters the observation (policy adapting: the autonomy acts after the human, §5.2.1) and
   opens a short-horizon step whose evidence ``g*`` comes from Eq. 2 — EXP-4 records ``g*``,
   EXP-5 also aligns with it.
2. The policy's probabilities: π0, or the SHFT posterior π_sh (Eq. 1) while the experiment
   enables SHFT and a short-horizon step is open. The autonomy proposes ``argmax``.
3. The operator rates the proposal (``b2``, recorded in every experiment, §6.3) and may
   override it (``b1``). On an override the robot returns to ``s`` and the overridden
   action is recorded with ``R4 = −1`` (``next_obs == obs``); then, where the experiment
   allows (EXP-3 onward), the human's direct action is executed (behaviour probability 1,
   an expert sample; with SHFT it opens a short-horizon step), otherwise the next best action
   of ``argsort(−probs)`` that was not overridden at ``s`` is proposed, and so on down the
   ranking. The last permissible action left cannot be overridden.
4. The chosen action is executed; ``R = cᵀ[R1, R2, R3, R4]`` over the experiment's live
   terms (:mod:`shared_autonomy.rewards`).

The expert sample of step 3 is recorded with the observation the autonomy decided on (before
the human's action entered it): the long-horizon update then learns to take, unprompted,
the action the human had to give.

A signal the prompt does not allow raises :class:`~shared_autonomy.channels.SignalRefused`
and the whole protocol step is rolled back: world, robot and records are as before it.

>>> from shared_autonomy.channels import EXPERIMENTS
>>> from shared_autonomy.env import FellerBuncherEnv
>>> from shared_autonomy.operators import ScriptedOperator
>>> from shared_autonomy.session import UniformPolicy
>>> session = Session(FellerBuncherEnv(), UniformPolicy(), ScriptedOperator(), EXPERIMENTS["EXP-1"])
>>> result = session.run_episode(seed=0)
>>> result.terminated or result.truncated, result.transitions[0].source.value
(True, 'autonomy')
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from shared_autonomy.arbitration import Arbitration, Learns, make_arbitration
from shared_autonomy.channels import (
    Allowed,
    ExperimentConfig,
    Moment,
    Prompt,
    SignalRefused,
    Signals,
    WorldView,
    require,
)
from shared_autonomy.env.actions import N_ACTIONS
from shared_autonomy.env.feller_buncher import FellerBuncherEnv
from shared_autonomy.env.geometry import next_cell
from shared_autonomy.errors import RobotLost
from shared_autonomy.inference import InferenceConfig, ShortHorizonStep
from shared_autonomy.operators.base import (
    EpisodeInterrupted,
    EpisodeStart,
    Operator,
    OperatorGone,
    Pausable,
    ShowsPlan,
)
from shared_autonomy.robot.backend import RobotBackend
from shared_autonomy.session.decision import Decision, PolicyLike, behaviour_prob, policy_prior
from shared_autonomy.session.plan import planned_cells
from shared_autonomy.session.records import (
    LastObservation,
    make_transition,
    overridden_transition,
    situation_of,
    world_view_of,
)
from shared_autonomy.session.result import EpisodeResult
from shared_autonomy.session.timing import PromptClock, PromptTime
from shared_autonomy.transitions import Source, Transition

FloatArray = NDArray[np.float64]

# The channels the protocol opens at its prompts (the same few every step).
_DIRECT = Allowed(direct=True)
_RATE_OR_OVERRIDE = Allowed(rating=True, override=True)
_RATE_LAST = Allowed(
    rating=True, hint="this is the last permissible action not yet overridden here"
)


class Session:
    """One operator, one policy, one experiment: runs episodes step by step.

    Args:
        env: the world; its layout and encoder must be the policy's.
        policy: gives π0 (``probabilities(obs, mask)``).
        operator: answers the prompts (:class:`~shared_autonomy.operators.Operator`).
        experiment: which channels, reward terms and fine-tunings are live (Table 2).
        inference: settings of the short-horizon fine-tuning (paper's rule by default).
        backend: an optional robot backend that executes every move (Block VIII): a
            proposal is executed before the operator answers, and undone on an override.
        arbitration: how the proposal is made from π0 and the human's inputs
            (:mod:`shared_autonomy.arbitration`); default the experiment's
            (:attr:`~shared_autonomy.channels.ExperimentConfig.method`, default settings).
    """

    def __init__(
        self,
        env: FellerBuncherEnv,
        policy: PolicyLike,
        operator: Operator,
        experiment: ExperimentConfig,
        inference: InferenceConfig | None = None,
        backend: RobotBackend | None = None,
        arbitration: Arbitration | None = None,
    ) -> None:
        self.env = env
        self.policy = policy
        self.operator = operator
        self.experiment = experiment
        self.backend = backend
        if arbitration is None:
            arbitration = make_arbitration(experiment.method, env.layout)
        self.arbitration = arbitration
        self._learner = arbitration if isinstance(arbitration, Learns) else None
        """The arbitration, where it learns across episodes (its learning is undone with a
        step that is rolled back)."""
        self.shft = ShortHorizonStep(env.layout, arbitration.inference or inference)
        self.lh_step = 0
        self.transitions: list[Transition] = []
        self.n_direct = 0
        self._plan_start = True
        self._ended = True
        self._terminated = False
        self._truncated = False
        self._robot_moves = 0
        self._pending: list[Transition] = []
        self._view: WorldView | None = None
        self._after = LastObservation()
        self.clock = PromptClock()
        self.timings: list[PromptTime | None] = []
        """When each record's prompt was shown and how long it took to answer (parallel to
        :attr:`transitions`; see :mod:`~shared_autonomy.session.timing`)."""
        self._times: list[PromptTime | None] = []
        self._asked: PromptTime | None = None
        self._paused: Callable[[], float] | None = None
        self._plans = False
        """Whether the operator shows the autonomy's plan (then each proposal carries one)."""

    # ------------------------------------------------------------------ episode

    def reset(self, seed: int | None = None, lh_step: int = 0) -> None:
        """Start an episode: reset the world, the SH step and the records; tell the operator.

        Without a ``seed`` the operator's episode seed is drawn from the world's generator,
        as Gymnasium does: the first unseeded reset draws fresh randomness, and later ones
        go on from where a seeded reset put it (every unseeded episode used to hand the
        operator seed 0, replaying one goal change and one set of rating slips)."""
        self.env.reset(seed=seed)
        if seed is None:
            seed = int(self.env.np_random.integers(2**31))
        self.shft.reset()
        self.lh_step = lh_step
        self.transitions = []
        self.timings = []
        operator = self.operator
        self._paused = operator.paused_s if isinstance(operator, Pausable) else None
        self._plans = isinstance(operator, ShowsPlan) and bool(operator.shows_plan)
        self.n_direct = 0
        self._after.clear()
        self._plan_start = True
        self._ended = self._terminated = self._truncated = False
        if self.backend is not None:
            self.backend.home()
        layout = self.env.layout
        self.operator.begin_episode(
            EpisodeStart(
                experiment=self.experiment.name,
                lh_step=lh_step,
                seed=int(seed),
                objects=layout.objects,
                storage=layout.storage,
            )
        )
        # The episode begins once the operator has begun it: a console's gate (after a replay,
        # or before the first episode after a restart) waits inside begin_episode, and that
        # wait was counted into every prompt's shown_s.
        self.clock.restart()

    def stop(self) -> None:
        """End the episode after its last executed step (the experimenter ended it): it counts
        as truncated, as at the step limit."""
        self._ended = self._truncated = True

    @property
    def done(self) -> bool:
        """The episode succeeded or reached its step limit."""
        return self._ended

    def run_episode(self, seed: int | None = None, lh_step: int = 0) -> EpisodeResult:
        """Reset, then step until the episode succeeds or reaches the step limit."""
        self.reset(seed=seed, lh_step=lh_step)
        while not self._ended:
            self.step()
        self.operator.end_episode(self._terminated)
        return self.result()

    def result(self) -> EpisodeResult:
        """The records and metrics of the episode so far."""
        return EpisodeResult(
            transitions=list(self.transitions),
            terminated=self._terminated,
            truncated=self._truncated,
            elapsed=float(self.env.state.elapsed[0]),
            n_direct=self.n_direct,
        )

    # ------------------------------------------------------------------ one protocol step

    def step(self) -> list[Transition]:
        """Run one protocol step (prompts until an action is executed); return its records.

        Raises:
            SignalRefused: the operator sent a signal the prompt did not allow; the world,
                the robot, the SH step, what the arbitration learned and the records are as
                before the step (so too on ``EpisodeInterrupted``, and on any error of the
                robot, the operator or the policy, which is raised again: the robot's moves
                of the step are then undone as far as it still can; after
                :class:`~shared_autonomy.errors.RobotLost`,
                :class:`~shared_autonomy.operators.base.OperatorGone` or Ctrl-C they are not,
                and its pose is unknown until it is homed, as the next episode does).
        """
        if self._ended:
            raise SignalRefused("the episode has ended: call reset() for the next one")
        world = self.env.snapshot()
        saved = (dict(self.shft.__dict__), self._plan_start, self.n_direct)
        learned = None if self._learner is None else self._learner.learned()
        pending: list[Transition] = []
        self._pending = pending
        self._times = []
        self._robot_moves = 0
        # The operator's view is the same at every prompt of the step: the world changes only
        # when the step's action is executed, at its end.
        self._view = world_view_of(self.env)
        try:
            self._protocol_step()
        except BaseException as error:
            # A refused signal, an interruption, or a robot, operator or policy that failed:
            # the step is undone, and the caller may retry it or stop.
            self.env.restore(world)
            self.shft.__dict__.clear()
            self.shft.__dict__.update(saved[0])
            self._plan_start, self.n_direct = saved[1], saved[2]
            if self._learner is not None and learned is not None:
                self._learner.restore(learned)
            expected = isinstance(error, SignalRefused | EpisodeInterrupted)
            # A robot that is lost cannot take its moves back (each would wait out the arrival
            # limit), and a run that stops (the operator gone, Ctrl-C) leaves it where it is:
            # its pose is unknown until the next episode homes it.
            stops = isinstance(error, RobotLost | OperatorGone) or not isinstance(error, Exception)
            for _ in range(0 if stops else self._robot_moves):
                if self.backend is not None:
                    if expected:
                        self.backend.undo()
                    else:  # the robot may be what failed: the first error is the one to see
                        with contextlib.suppress(Exception):
                            self.backend.undo()
            raise
        finally:
            self._view = None
        self.transitions.extend(pending)
        self.timings.extend(self._times)
        return pending

    @property
    def last_timings(self) -> list[PromptTime | None]:
        """The prompt times of the records :meth:`step` last returned, in the same order."""
        return self._times

    def _add(self, record: Transition, asked: PromptTime | None) -> None:
        """Keep ``record`` of this step, with the time of the prompt that produced it."""
        self._pending.append(record)
        self._times.append(asked)

    def _protocol_step(self) -> None:
        exp = self.experiment
        human: int | None = None
        plan: float | None = None
        if self._plan_start and exp.direct_after_unload:
            human = self._ask(Moment.PLAN_START, _DIRECT).direct_action
            plan = None if self._asked is None else self._asked.decision_s
            if human is not None:
                self._human_acted(human)
        self._plan_start = False
        shown = self._decide(human, self._view)
        probs = shown.probs
        source = shown.source
        overridden: list[int] = []
        proposal = shown.proposal
        mask = shown.mask.tolist()
        while True:
            remaining = [a for a in range(N_ACTIONS) if mask[a] and a not in overridden]
            last = len(remaining) == 1
            route = (
                planned_cells(self.env, self.policy, self.arbitration, self.shft, proposal)
                if self._plans
                else ()
            )
            self._robot_move(proposal)
            signals = self._ask(
                Moment.PROPOSAL,
                _RATE_LAST if last else _RATE_OR_OVERRIDE,
                proposal=proposal,
                proposed_by=source.value,
                probs=probs,
                prior=shown.prior,
                goal=shown.goal,
                overridden=tuple(overridden),
                plan=route,
            )
            asked = self._asked
            if plan is not None and asked is not None:  # the plan's time, on its first record
                asked, plan = replace(asked, plan_decision_s=plan), None
            behaviour = behaviour_prob(probs, proposal, remaining, source)
            if not signals.override:
                self._add(
                    self._execute(shown, proposal, source, behaviour, signals.rating, human), asked
                )
                return
            self._robot_undo()
            overridden.append(proposal)
            done = self._after_override(
                shown, tuple(overridden), source, behaviour, signals, human, asked
            )
            if done:
                return
            ranked = [int(a) for a in np.argsort(-probs, kind="stable")]
            proposal = next(a for a in ranked if mask[a] and a not in overridden)
            source = Source.NEXT_BEST

    # ------------------------------------------------------------------ pieces

    def _after_override(
        self,
        shown: Decision,
        overridden: tuple[int, ...],
        source: Source,
        behaviour: float,
        signals: Signals,
        human: int | None,
        asked: PromptTime | None,
    ) -> bool:
        """Record the proposal just overridden (``overridden[-1]``); where the experiment allows,
        ask for the human's direct action and execute it. True when it was (the step is over)."""
        proposal = overridden[-1]
        follow_up = None
        if self.experiment.direct_after_override:
            follow_up = self._ask(
                Moment.AFTER_OVERRIDE,
                _DIRECT,
                proposal=proposal,
                proposed_by=source.value,
                overridden=overridden,
            ).direct_action
        self._add(
            self._overridden(
                shown,
                proposal,
                source,
                behaviour,
                signals.rating,
                human if follow_up is None else follow_up,
            ),
            asked,
        )
        if follow_up is None:
            return False
        follow_time = self._asked  # the after-override prompt, the last one asked
        self._human_acted(follow_up)
        expert = replace(shown, probs=np.eye(N_ACTIONS)[follow_up], likelihood=None)
        self._robot_move(follow_up)
        self._add(self._execute(expert, follow_up, Source.HUMAN, 1.0, 0, follow_up), follow_time)
        return True

    def decide(self, human: int | None = None) -> Decision:
        """π0 at the current state, arbitrated with the human's inputs so far (the paper's:
        aligned by the SH step while SHFT is live and open); ``human`` is the direct action
        given at this step, if any.

        This is the per-step decision (encode, π0, arbitration); it changes nothing (what an
        arbitration that learns takes from ``human`` is put back).
        """
        if self._learner is None:
            return self._decide(human, self.world_view())
        learned = self._learner.learned()
        try:
            return self._decide(human, self.world_view())
        finally:
            self._learner.restore(learned)

    def _decide(self, human: int | None, view: WorldView | None) -> Decision:
        env = self.env
        obs, mask, prior = self._prior()
        situation = situation_of(env, prior, mask, human, self.shft, view)
        answer = self.arbitration.arbitrate(situation)
        return Decision(
            obs, mask, answer.probs, prior, answer.likelihood, answer.goal, answer.assisted
        )

    def _prior(self) -> tuple[NDArray[np.float32], NDArray[np.bool_], NDArray[np.float64]]:
        """The encoded state, its mask and π0 there (refused unless a distribution on the
        permissible actions)."""
        env = self.env
        obs, mask = self._after.observe(env), env.action_masks()
        return obs, mask, policy_prior(self.policy, obs, mask)

    def _ask(self, moment: Moment, allowed: Allowed, **shown: object) -> Signals:
        view = self._view if self._view is not None else self.world_view()
        prompt = Prompt(
            moment,
            allowed,
            view,
            self.experiment.name,
            self.lh_step,
            len(self.transitions) + len(self._pending),
            **shown,  # type: ignore[arg-type]
        )
        signals, self._asked = self.clock.timed(lambda: self.operator.respond(prompt), self._paused)
        return require(signals, allowed, view, prompt.overridden)

    def world_view(self) -> WorldView:
        """The world as the operator sees it now."""
        return world_view_of(self.env)

    def _human_acted(self, action: int) -> None:
        """A direct human action: into the observation, the evidence of a new SH step, and
        what an arbitration that learns from the person observes."""
        self.n_direct += 1
        env = self.env
        env.set_human_action(action)
        self.shft.open(env.cell, action, env.goal_space)
        if self._learner is not None:
            _, mask, prior = self._prior()
            self._learner.observe(situation_of(env, prior, mask, action, self.shft))

    def _robot_move(self, action: int) -> None:
        if self.backend is not None:
            cell = self.env.cell
            self.backend.move(cell, next_cell(cell, action))
            self._robot_moves += 1

    def _robot_undo(self) -> None:
        if self.backend is not None:
            self.backend.undo()
            self._robot_moves -= 1

    def _overridden(
        self,
        shown: Decision,
        action: int,
        proposed_by: Source,
        behaviour: float,
        rating: int,
        human: int | None,
    ) -> Transition:
        step = len(self.transitions) + len(self._pending)
        return overridden_transition(
            self.experiment, shown, action, proposed_by, behaviour, rating, human,
            cell=self.env.cell, lh_step=self.lh_step, step=step,
        )  # fmt: skip

    def _execute(
        self,
        shown: Decision,
        action: int,
        source: Source,
        behaviour: float,
        rating: int,
        human: int | None,
    ) -> Transition:
        env = self.env
        cell = env.cell
        next_obs, r1, terminated, truncated, events = env.advance(action)
        self._after.keep(env, next_obs)
        if self.backend is not None:
            if events.grabbed:
                self.backend.grab(env.cell)
            if events.unloaded:
                self.backend.release(env.cell)
        self._plan_start = events.unloaded > 0
        self._terminated, self._truncated = terminated, truncated
        self._ended = terminated or truncated
        return make_transition(
            self.experiment,
            shown,
            action,
            source,
            behaviour,
            rating,
            human,
            r1=r1,
            lh_step=self.lh_step,
            step=len(self.transitions) + len(self._pending),
            cell=cell,
            next_obs=next_obs,
            terminated=terminated,
            truncated=truncated,
            info={
                "task_r1": r1,
                "grabbed": events.grabbed,
                "unloaded": events.unloaded,
                "duration": events.duration,
            },
        )
