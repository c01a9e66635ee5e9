"""What a protocol step shows and records: the operator's view of the world, and the
:class:`~shared_autonomy.transitions.Transition` of an executed or overridden action."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from shared_autonomy.arbitration import Situation
from shared_autonomy.channels import ExperimentConfig, WorldView
from shared_autonomy.env.feller_buncher import FellerBuncherEnv
from shared_autonomy.inference import ShortHorizonStep
from shared_autonomy.rewards import reward_terms, total_reward
from shared_autonomy.session.decision import Decision
from shared_autonomy.transitions import Source, Transition


def world_view_of(env: FellerBuncherEnv) -> WorldView:
    """The world of ``env`` as the operator sees it now."""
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


def situation_of(
    env: FellerBuncherEnv,
    prior: NDArray[np.float64],
    mask: NDArray[np.bool_],
    human: int | None,
    shft: ShortHorizonStep,
) -> Situation:
    """What the arbitration sees at the current state of ``env``."""
    state = env.state
    objects = env.layout.objects
    return Situation(
        cell=env.cell,
        carried=int(state.carried[0]),
        standing=tuple(c for c, up in zip(objects, state.on_ground[0].tolist(), strict=True) if up),
        goal_space=tuple(env.goal_space),
        mask=mask,
        prior=prior,
        human_action=human,
        shft=shft,
    )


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
