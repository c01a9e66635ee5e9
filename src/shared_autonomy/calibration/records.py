"""What a person answered at each prompt, rebuilt from the stored protocol records.

The ``step`` table keeps every record the protocol returns (:mod:`shared_autonomy.session`),
not the prompts themselves; the likelihood of :mod:`.likelihood` needs the prompts: the world
the person saw, what was proposed and what they answered. A *protocol step* is a run of
``overridden`` records closed by the record that moved the world (the accepted proposal, a
next-best action, or the human's own ``human`` record); all its prompts show the world before
that move. Replaying the moves in the environment gives that world (standing objects,
carried, the permissible actions), and each prompt is read off its record:

- a **proposal** is every record that is not ``human``: its ``rating``, whether
  it was overridden, whether overriding was allowed (not for the last permissible action
  left at that state), and whether the same move had been proposed from the same cell before
  in the same plan (between two grabs or unloads of the episode: the model's loop rule);
- an **after-override window** (EXP-3 onward) follows each override: the human's direct
  action is the next record when that one is ``human``, else the window was left unused;
- a **plan-start window** (EXP-4, EXP-5: the episode's first step and the step after each
  unload): the direct action given there is not a record of its own, but it is in the
  observation every record of that protocol step carries (the encoders' human-action slot,
  which a grab or an unload clears, so it is "none" before the window).

The number of direct actions found is checked against the episode's own count.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from shared_autonomy.channels import ExperimentConfig, WorldView
from shared_autonomy.env.actions import N_ACTIONS
from shared_autonomy.env.feller_buncher import FellerBuncherEnv
from shared_autonomy.env.layout import Cell, Layout
from shared_autonomy.errors import ConfigError
from shared_autonomy.session.records import world_view_of
from shared_autonomy.transitions import Source, Transition


class StepRecord(NamedTuple):
    """One stored protocol record, the fields the likelihood reads."""

    source: str
    """``Source`` value: ``autonomy``, ``shft``, ``next_best``, ``overridden`` or ``human``."""
    cell: Cell
    action: int
    rating: int
    override: bool
    obs: NDArray[np.float32]
    """The observation the autonomy decided on (it carries a plan-start direct action)."""


class ProposalAnswer(NamedTuple):
    """A proposal prompt and the person's answer to it."""

    world: WorldView
    proposal: int
    rating: int
    """+1, −1, or 0 for no rating (the console lets a person skip it)."""
    override: bool
    override_allowed: bool
    repeated: bool
    """The same move was proposed from this cell before in this plan (the person sees a loop)."""


class DirectWindow(NamedTuple):
    """A prompt that opened the direct-action channel, and what the person gave there."""

    world: WorldView
    excluded: tuple[int, ...]
    """Actions already overridden at this state (the person's model does not pick them)."""
    action: int | None
    """The direct action given, or ``None`` when the window was left unused."""


@dataclass(frozen=True)
class EpisodeAnswers:
    """Every prompt of one episode, with the person's answers."""

    experiment: str
    proposals: tuple[ProposalAnswer, ...]
    windows: tuple[DirectWindow, ...]


def records_of(transitions: Iterable[Transition]) -> list[StepRecord]:
    """The records of an episode run in memory (``EpisodeResult.transitions``)."""
    return [
        StepRecord(
            t.source.value,
            (int(t.cell[0]), int(t.cell[1])),
            int(t.action),
            int(t.rating),
            bool(t.override),
            np.asarray(t.obs, dtype=np.float32),
        )
        for t in transitions
    ]


def _protocol_steps(records: Sequence[StepRecord], where: str) -> list[list[StepRecord]]:
    steps: list[list[StepRecord]] = []
    current: list[StepRecord] = []
    for record in records:
        current.append(record)
        if record.source != Source.OVERRIDDEN.value:
            steps.append(current)
            current = []
    if current:
        raise ConfigError(
            f"{where}: the last record is an override with no action after it; the episode "
            "was not written to its end (only complete episodes can be calibrated on)"
        )
    return steps


def _plan_start_action(obs: NDArray[np.float32], layout: Layout, where: str) -> int | None:
    """The human action in the encoders' slot (after the cell one-hot, carried and Δθ)."""
    start = layout.n_cells + 2
    slot = np.asarray(obs[start : start + N_ACTIONS + 1], dtype=np.float64)
    if slot.shape != (N_ACTIONS + 1,) or sorted(slot.tolist()) != [0.0] * N_ACTIONS + [1.0]:
        raise ConfigError(
            f"{where}: the observation has no human-action slot at columns {start}.."
            f"{start + N_ACTIONS} (layout {layout.name!r}); the records were written with "
            "another layout or encoder: pass the study's layout with --layout"
        )
    index = int(slot.argmax())
    return None if index == N_ACTIONS else index


def episode_answers(
    layout: Layout,
    experiment: ExperimentConfig,
    records: Sequence[StepRecord],
    n_direct: int | None = None,
    where: str = "episode",
) -> EpisodeAnswers:
    """Replay one episode's records and read every prompt's answer off them.

    Args:
        n_direct: the episode's stored count of direct actions, checked if given.
        where: names the episode in error messages.

    Raises:
        ConfigError: the records do not replay in ``layout`` (another layout), or the direct
            actions found disagree with ``n_direct``.
    """
    env = FellerBuncherEnv(layout=layout)
    env.reset()
    proposals: list[ProposalAnswer] = []
    windows: list[DirectWindow] = []
    plan_start = True
    plan: tuple[int, int] = (-1, -1)
    seen: set[tuple[Cell, int]] = set()
    for records_of_step in _protocol_steps(records, where):
        world = world_view_of(env)
        if (len(world.standing), world.carried) != plan:  # a grab or an unload: a new plan
            plan, seen = (len(world.standing), world.carried), set()
        _check_cells(records_of_step, world, layout, where)
        if plan_start and experiment.direct_after_unload:
            given = _plan_start_action(records_of_step[0].obs, layout, where)
            windows.append(DirectWindow(world, (), given))
        _read_step(records_of_step, world, experiment, seen, proposals, windows)
        move = records_of_step[-1].action
        if not world.mask[move]:
            raise ConfigError(
                f"{where}: action {move} is impermissible at {list(world.cell)} in layout "
                f"{layout.name!r}: pass the study's layout with --layout"
            )
        *_, info = env.step(move)
        plan_start = bool(info["unloaded"])
    found = sum(w.action is not None for w in windows)
    if n_direct is not None and found != n_direct:
        raise ConfigError(
            f"{where}: {found} direct actions in the records, {n_direct} in the episode's "
            "metrics; the records are incomplete or were written by another protocol"
        )
    return EpisodeAnswers(experiment.name, tuple(proposals), tuple(windows))


def _check_cells(
    records_of_step: Sequence[StepRecord], world: WorldView, layout: Layout, where: str
) -> None:
    for record in records_of_step:
        if record.cell != world.cell:
            raise ConfigError(
                f"{where}: a record at cell {list(record.cell)} where the replay in layout "
                f"{layout.name!r} is at {list(world.cell)}: pass the study's layout with "
                "--layout"
            )


def _read_step(
    records_of_step: Sequence[StepRecord],
    world: WorldView,
    experiment: ExperimentConfig,
    seen: set[tuple[Cell, int]],
    proposals: list[ProposalAnswer],
    windows: list[DirectWindow],
) -> None:
    """Append the answers of one protocol step: each proposal shown, and the direct-action
    window after each override where the experiment opens one."""
    overridden: list[int] = []
    for index, record in enumerate(records_of_step):
        if record.source == Source.HUMAN.value:
            break
        left = [a for a in range(N_ACTIONS) if world.mask[a] and a not in overridden]
        shown = (world.cell, record.action)
        proposals.append(
            ProposalAnswer(
                world,
                record.action,
                record.rating,
                record.override,
                len(left) > 1,
                shown in seen,
            )
        )
        seen.add(shown)
        if record.override:
            overridden.append(record.action)
            if experiment.direct_after_override:
                after = records_of_step[index + 1]
                given = after.action if after.source == Source.HUMAN.value else None
                windows.append(DirectWindow(world, tuple(overridden), given))
