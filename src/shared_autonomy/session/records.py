"""What a protocol step shows and records: the operator's view of the world, and the
:class:`~shared_autonomy.transitions.Transition` of an executed or overridden action."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from shared_autonomy.arbitration import Situation
from shared_autonomy.channels import ExperimentConfig, WorldView
from shared_autonomy.env.encoding import ObsArray
from shared_autonomy.env.feller_buncher import FellerBuncherEnv
from shared_autonomy.env.world import WorldState
from shared_autonomy.inference import ShortHorizonStep
from shared_autonomy.rewards import reward_terms, total_reward
from shared_autonomy.session.decision import Decision
from shared_autonomy.transitions import Source, Transition


def world_view_of(env: FellerBuncherEnv) -> WorldView:
    """The world of ``env`` as the operator sees it now."""
    state, tables, layout = env.state, env.tables, env.layout
    up = state.on_ground[0].tolist()
    carried = int(state.carried[0])
    cell = int(state.cell[0])
    objects = layout.objects
    standing = tuple(c for c, u in zip(objects, up, strict=True) if u)
    # The goal space G by the rule of world.goal_membership, from the flags just read.
    goal_space = standing if carried < layout.capacity else ()
    if carried > 0:
        goal_space = (*goal_space, layout.storage)
    return WorldView(
        cell=tables.cell_tuples[cell],
        carried=carried,
        capacity=layout.capacity,
        standing=standing,
        storage=layout.storage,
        goal_space=goal_space,
        mask=tables.mask_tuples[cell],
    )


def situation_of(
    env: FellerBuncherEnv,
    prior: NDArray[np.float64],
    mask: NDArray[np.bool_],
    human: int | None,
    shft: ShortHorizonStep,
    view: WorldView | None = None,
) -> Situation:
    """What the arbitration sees at the current state of ``env`` (``view``: its
    :func:`world_view_of`, when the caller has it already)."""
    if view is None:
        view = world_view_of(env)
    return Situation(
        cell=view.cell,
        carried=view.carried,
        standing=view.standing,
        goal_space=view.goal_space,
        mask=mask,
        prior=prior,
        human_action=human,
        shft=shft,
    )


class LastObservation:
    """The observation the last executed action returned, handed to the next decision while
    the world is still where that action left it, so that a state is not encoded twice.

    Only a step (which counts), a direct action (the human-action slot), a reset (a new state)
    or a restore change the world; a protocol step rolled back restores it to where the last
    executed action left it.
    """

    def __init__(self) -> None:
        self._held: tuple[WorldState, int, int, ObsArray] | None = None

    def keep(self, env: FellerBuncherEnv, obs: ObsArray) -> None:
        """Hold ``obs``, the observation of ``env`` after the action just executed."""
        state = env.state
        self._held = (state, int(state.steps[0]), int(state.human_action[0]), obs)

    def clear(self) -> None:
        self._held = None

    def observe(self, env: FellerBuncherEnv) -> ObsArray:
        """``env.observe()``: a copy of the held observation when it is still the world's."""
        state, held = env.state, self._held
        if (
            held is not None
            and held[0] is state
            and held[1] == int(state.steps[0])
            and held[2] == int(state.human_action[0])
        ):
            return held[3].copy()
        return env.observe()


def make_transition(
    experiment: ExperimentConfig,
    shown: Decision,
    action: int,
    source: Source,
    behaviour: float,
    rating: int,
    human: int | None,
    *,
    r1: float,
    override: bool = False,
    lh_step: int,
    step: int,
    **outcome: Any,
) -> Transition:
    """The record of ``action`` decided as ``shown``, its reward terms from the task reward
    ``r1``, the rating, the deviation from ``human`` and the ``override``; ``outcome`` holds
    ``cell``, ``next_obs``, ``terminated``, ``truncated``, ``info`` and, for an overridden
    action, ``proposed_by``."""
    terms = reward_terms(experiment, r1, action, human, rating, override=override)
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
        reward=total_reward(terms, experiment),
        task_reward=experiment.weights[0] * terms.r1,
        lh_step=lh_step,
        step=step,
        cell=outcome.pop("cell"),
        rating=rating,
        direct_action=human,
        goal=shown.goal,
        prior=shown.prior,
        likelihood=shown.likelihood,
        override=override,
        **outcome,
    )


def overridden_transition(
    experiment: ExperimentConfig,
    shown: Decision,
    action: int,
    proposed_by: Source,
    behaviour: float,
    rating: int,
    human: int | None,
    *,
    cell: tuple[int, int],
    lh_step: int,
    step: int,
) -> Transition:
    """The record of ``action``, proposed by ``proposed_by`` at ``cell`` and overridden: no
    task reward, the world back at ``s`` (``next_obs == obs``)."""
    return make_transition(
        experiment,
        shown,
        action,
        Source.OVERRIDDEN,
        behaviour,
        rating,
        human,
        r1=0.0,
        override=True,
        lh_step=lh_step,
        step=step,
        cell=cell,
        next_obs=shown.obs,
        terminated=False,
        truncated=False,
        proposed_by=proposed_by,
        info={"task_r1": 0.0},
    )
