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
>>> session = Session(FellerBuncherEnv(), UniformPolicy(), ScriptedOperator(), EXPERIMENTS["EXP-1"])
>>> result = session.run_episode(seed=0)
>>> result.terminated or result.truncated, result.transitions[0].source.value
(True, 'autonomy')
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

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
from shared_autonomy.env.layout import Cell
from shared_autonomy.inference import InferenceConfig, ShortHorizonStep
from shared_autonomy.operators.base import EpisodeStart, Operator
from shared_autonomy.rewards import (
    RewardTerms,
    deviation_term,
    live_terms,
    override_term,
    satisfaction_term,
    total_reward,
)
from shared_autonomy.robot.backend import RobotBackend
from shared_autonomy.transitions import Source, Transition

FloatArray = NDArray[np.float64]


class PolicyLike(Protocol):
    """Anything that gives action probabilities for one encoded state and its mask."""

    def probabilities(
        self, obs: NDArray[np.float32], mask: NDArray[np.bool_]
    ) -> NDArray[np.float64]: ...


class UniformPolicy:
    """Equal probability on every permissible action (a baseline and a test double)."""

    def probabilities(self, obs: NDArray[np.float32], mask: NDArray[np.bool_]) -> FloatArray:
        weights = np.asarray(mask, dtype=np.float64)
        probs: FloatArray = weights / weights.sum(axis=-1, keepdims=True)
        return probs


@dataclass
class EpisodeResult:
    """Every transition of one episode and the per-episode metrics of paper §6.3."""

    transitions: list[Transition]
    terminated: bool
    truncated: bool
    elapsed: float
    """Option time of the episode, s."""
    direct_actions: int = 0
    """Direct actions the human gave (at plan starts and after overrides)."""

    @property
    def length(self) -> int:
        """Actions the robot performed, overridden ones included (each was executed, then
        undone): the denominator of the paper's literal per-length metrics."""
        return len(self.transitions)

    @property
    def shown(self) -> int:
        """Autonomous actions shown to the person (every record whose source is not
        ``human``: proposals of π0 or SHFT, next-best ones, and the overridden ones): the
        actions the person could rate, the denominator of the §6.3 rates."""
        return sum(t.source is not Source.HUMAN for t in self.transitions)

    @property
    def executed(self) -> int:
        """Actions that moved the world (the length without the overridden ones)."""
        return sum(t.source is not Source.OVERRIDDEN for t in self.transitions)

    @property
    def positives(self) -> int:
        return sum(t.satisfaction > 0 for t in self.transitions)

    @property
    def negatives(self) -> int:
        return sum(t.satisfaction < 0 for t in self.transitions)

    @property
    def overrides(self) -> int:
        return sum(t.override for t in self.transitions)

    @property
    def satisfaction(self) -> float:
        """User satisfaction (§6.3): positive evaluations per autonomous action shown.

        The person's own direct actions cannot be rated, so they are not in the denominator
        (dividing by them would lower the experiments that allow direct actions by design).
        """
        return self.positives / max(self.shown, 1)

    @property
    def override_rate(self) -> float:
        """User overrides (§6.3): overrides per autonomous action shown."""
        return self.overrides / max(self.shown, 1)

    @property
    def satisfaction_per_length(self) -> float:
        """The paper's literal user satisfaction: positive evaluations per episode length."""
        return self.positives / max(self.length, 1)

    @property
    def overrides_per_length(self) -> float:
        """The paper's literal user overrides: overrides per episode length."""
        return self.overrides / max(self.length, 1)

    @property
    def task_return(self) -> float:
        """Σ R1 over the episode (the task reward, whatever the experiment's weights)."""
        return float(sum(_task_r1(t) for t in self.transitions))

    @property
    def success(self) -> bool:
        return self.terminated


@dataclass(frozen=True, eq=False)
class Decision:
    """The autonomy's decision at ``s``: what it shows, and what every record of the step shares."""

    obs: NDArray[np.float32]
    mask: NDArray[np.bool_]
    probs: FloatArray
    """The probabilities the proposal is the ``argmax`` of (π_sh when SHFT aligned it)."""
    prior: FloatArray
    """π0 at ``s``."""
    likelihood: FloatArray | None
    """``p(g* | a, s)`` when SHFT aligned the decision, else ``None``."""
    goal: Cell | None
    """g* of the open short-horizon step, if any (recorded in EXP-4 too)."""

    @property
    def proposal(self) -> int:
        """``argmax`` of :attr:`probs` (the first maximum, as ``np.argmax``)."""
        probs = self.probs.tolist()
        return probs.index(max(probs))  # type: ignore[no-any-return]

    @property
    def source(self) -> Source:
        return Source.SHFT if self.likelihood is not None else Source.AUTONOMY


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
    """

    def __init__(
        self,
        env: FellerBuncherEnv,
        policy: PolicyLike,
        operator: Operator,
        experiment: ExperimentConfig,
        inference: InferenceConfig | None = None,
        backend: RobotBackend | None = None,
    ) -> None:
        self.env = env
        self.policy = policy
        self.operator = operator
        self.experiment = experiment
        self.backend = backend
        self.shft = ShortHorizonStep(env.layout, inference)
        self.episode = 0
        self.lh_step = 0
        self.transitions: list[Transition] = []
        self.direct_actions = 0
        self._plan_start = True
        self._ended = True
        self._terminated = False
        self._truncated = False
        self._robot_moves = 0
        self._pending: list[Transition] = []

    # ------------------------------------------------------------------ episode

    def reset(self, seed: int | None = None, episode: int = 0, lh_step: int = 0) -> None:
        """Start an episode: reset the world, the SH step and the records; tell the operator."""
        self.env.reset(seed=seed)
        self.shft.reset()
        self.episode, self.lh_step = episode, lh_step
        self.transitions = []
        self.direct_actions = 0
        self._plan_start = True
        self._ended = self._terminated = self._truncated = False
        if self.backend is not None:
            self.backend.home()
        layout = self.env.layout
        self.operator.begin_episode(
            EpisodeStart(
                experiment=self.experiment.name,
                episode=episode,
                lh_step=lh_step,
                seed=0 if seed is None else int(seed),
                objects=layout.objects,
                storage=layout.storage,
            )
        )

    @property
    def done(self) -> bool:
        """The episode succeeded or reached its step limit."""
        return self._ended

    def run_episode(
        self, seed: int | None = None, episode: int = 0, lh_step: int = 0
    ) -> EpisodeResult:
        """Reset, then step until the episode succeeds or reaches the step limit."""
        self.reset(seed=seed, episode=episode, lh_step=lh_step)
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
            direct_actions=self.direct_actions,
        )

    # ------------------------------------------------------------------ one protocol step

    def step(self) -> list[Transition]:
        """Run one protocol step (prompts until an action is executed); return its records.

        Raises:
            SignalRefused: the operator sent a signal the prompt did not allow; the world,
                the robot, the SH step and the records are as before the step.
        """
        if self._ended:
            raise SignalRefused("the episode has ended: call reset() for the next one")
        world = self.env.snapshot()
        saved = (dict(self.shft.__dict__), self._plan_start, self.direct_actions)
        pending: list[Transition] = []
        self._pending = pending
        self._robot_moves = 0
        try:
            self._protocol_step(pending)
        except SignalRefused:
            self.env.restore(world)
            self.shft.__dict__.clear()
            self.shft.__dict__.update(saved[0])
            self._plan_start, self.direct_actions = saved[1], saved[2]
            for _ in range(self._robot_moves):
                if self.backend is not None:
                    self.backend.undo()
            raise
        self.transitions.extend(pending)
        return pending

    def _protocol_step(self, pending: list[Transition]) -> None:
        exp = self.experiment
        human: int | None = None
        if self._plan_start and exp.direct_after_unload:
            human = self._ask(Moment.PLAN_START, Allowed(direct=True)).direct_action
            if human is not None:
                self._human_acted(human)
        self._plan_start = False
        shown = self.decide()
        probs = shown.probs
        source = shown.source
        overridden: list[int] = []
        proposal = shown.proposal
        while True:
            remaining = [a for a in range(N_ACTIONS) if shown.mask[a] and a not in overridden]
            last = len(remaining) == 1
            self._robot_move(proposal)
            signals = self._ask(
                Moment.PROPOSAL,
                Allowed(
                    satisfaction=True,
                    override=not last,
                    hint="this is the last permissible action not yet overridden here"
                    if last
                    else "",
                ),
                proposal=proposal,
                proposed_by=source.value,
                probs=probs,
                prior=shown.prior,
                goal=shown.goal,
                overridden=tuple(overridden),
            )
            behaviour = _behaviour_prob(probs, proposal, remaining, source)
            if not signals.override:
                pending.append(
                    self._execute(shown, proposal, source, behaviour, signals.satisfaction, human)
                )
                return
            self._robot_undo()
            overridden.append(proposal)
            follow_up = None
            if exp.direct_after_override:
                follow_up = self._ask(
                    Moment.AFTER_OVERRIDE,
                    Allowed(direct=True),
                    proposal=proposal,
                    proposed_by=source.value,
                    overridden=tuple(overridden),
                ).direct_action
            pending.append(
                self._overridden(
                    shown,
                    proposal,
                    source,
                    behaviour,
                    signals.satisfaction,
                    human if follow_up is None else follow_up,
                )
            )
            if follow_up is not None:
                self._human_acted(follow_up)
                expert = replace(shown, probs=np.eye(N_ACTIONS)[follow_up], likelihood=None)
                self._robot_move(follow_up)
                pending.append(self._execute(expert, follow_up, Source.HUMAN, 1.0, 0, follow_up))
                return
            ranked = [int(a) for a in np.argsort(-probs, kind="stable")]
            proposal = next(a for a in ranked if shown.mask[a] and a not in overridden)
            source = Source.NEXT_BEST

    # ------------------------------------------------------------------ pieces

    def decide(self) -> Decision:
        """π0 at the current state, aligned by the SH step when SHFT is live and open.

        This is the per-step decision (encode, π0, SHFT posterior); it changes nothing.
        """
        env = self.env
        obs, mask = env.observe(), env.action_masks()
        prior = np.asarray(self.policy.probabilities(obs, mask), dtype=np.float64)
        aligned = self.shft.aligned(env.cell, env.goal_space, prior, mask)
        if aligned is None:
            return Decision(obs, mask, prior, prior, None, None)
        if not self.experiment.shft:  # EXP-4 records the inferred goal but does not align
            return Decision(obs, mask, prior, prior, None, aligned.goal)
        posterior = np.array(aligned.posterior)
        likelihood = np.array(aligned.likelihoods)
        return Decision(obs, mask, posterior, prior, likelihood, aligned.goal)

    def _ask(self, moment: Moment, allowed: Allowed, **shown: object) -> Signals:
        view = self.world_view()
        prompt = Prompt(
            moment,
            allowed,
            view,
            self.experiment.name,
            self.episode,
            self.lh_step,
            len(self.transitions) + len(self._pending),
            **shown,  # type: ignore[arg-type]
        )
        return require(self.operator.respond(prompt), allowed, view)

    def world_view(self) -> WorldView:
        """The world as the operator sees it now."""
        env = self.env
        state, tables = env.state, env.tables
        standing = tuple(
            c for c, up in zip(env.layout.objects, state.on_ground[0].tolist(), strict=True) if up
        )
        cell = int(state.cell[0])
        return WorldView(
            cell=tables.cell_tuples[cell],
            carried=int(state.carried[0]),
            capacity=env.layout.capacity,
            standing=standing,
            storage=env.layout.storage,
            goal_space=tuple(env.goal_space),
            mask=tables.mask_tuples[cell],
        )

    def _human_acted(self, action: int) -> None:
        """A direct human action: into the observation, and the evidence of a new SH step."""
        self.direct_actions += 1
        self.env.set_human_action(action)
        self.shft.open(self.env.cell, action, self.env.goal_space)

    def _robot_move(self, action: int) -> None:
        if self.backend is not None:
            cell = self.env.cell
            self.backend.move(cell, next_cell(cell, action))
            self._robot_moves += 1

    def _robot_undo(self) -> None:
        if self.backend is not None:
            self.backend.undo()
            self._robot_moves -= 1

    def _record(
        self,
        shown: Decision,
        action: int,
        source: Source,
        behaviour: float,
        terms: RewardTerms,
        satisfaction: int,
        human: int | None,
        **outcome: Any,
    ) -> Transition:
        return Transition(
            obs=shown.obs,
            mask=shown.mask,
            probs=shown.probs,
            action=action,
            source=source,
            behaviour_prob=behaviour,
            r1=terms.r1,
            r2=terms.r2,
            r3=terms.r3,
            r4=terms.r4,
            reward=total_reward(terms, self.experiment),
            task_reward=self.experiment.weights[0] * terms.r1,
            episode=self.episode,
            step=len(self.transitions) + len(self._pending),
            cell=outcome.pop("cell"),
            satisfaction=satisfaction,
            direct_action=human,
            goal=shown.goal,
            prior=shown.prior,
            likelihood=shown.likelihood,
            **outcome,
        )

    def _overridden(
        self,
        shown: Decision,
        action: int,
        proposed_by: Source,
        behaviour: float,
        satisfaction: int,
        human: int | None,
    ) -> Transition:
        terms = self._terms(0.0, action, human, satisfaction, override=True)
        return self._record(
            shown,
            action,
            Source.OVERRIDDEN,
            behaviour,
            terms,
            satisfaction,
            human,
            cell=self.env.cell,
            next_obs=shown.obs,
            terminated=False,
            truncated=False,
            override=True,
            proposed_by=proposed_by,
            info={"task_r1": 0.0},
        )

    def _execute(
        self,
        shown: Decision,
        action: int,
        source: Source,
        behaviour: float,
        satisfaction: int,
        human: int | None,
    ) -> Transition:
        env = self.env
        cell = env.cell
        next_obs, r1, terminated, truncated, info = env.step(action)
        if self.backend is not None:
            if info["grabbed"]:
                self.backend.grab(env.cell)
            if info["unloaded"]:
                self.backend.release(env.cell)
        self._plan_start = bool(info["unloaded"])
        self._terminated, self._truncated = terminated, truncated
        self._ended = terminated or truncated
        terms = self._terms(float(r1), action, human, satisfaction, override=False)
        return self._record(
            shown,
            action,
            source,
            behaviour,
            terms,
            satisfaction,
            human,
            cell=cell,
            next_obs=next_obs,
            terminated=terminated,
            truncated=truncated,
            info={
                "task_r1": float(r1),
                "grabbed": bool(info["grabbed"]),
                "unloaded": int(info["unloaded"]),
                "duration": float(info["duration"]),
            },
        )

    def _terms(
        self, r1: float, action: int, human: int | None, satisfaction: int, override: bool
    ) -> RewardTerms:
        raw = RewardTerms(
            r1=r1,
            r2=deviation_term(action, human),
            r3=satisfaction_term(satisfaction),
            r4=override_term(override),
        )
        return live_terms(raw, self.experiment)


def _task_r1(transition: Transition) -> float:
    value = transition.info.get("task_r1", transition.r1)
    return float(value) if isinstance(value, int | float) else 0.0


def _behaviour_prob(probs: FloatArray, action: int, remaining: list[int], source: Source) -> float:
    """Probability of ``action`` under the behaviour that chose it (see Transition)."""
    if source is Source.NEXT_BEST:
        mass = float(sum(probs[a] for a in remaining))
        return float(probs[action]) / mass if mass > 0 else 1.0 / len(remaining)
    return float(probs[action])
