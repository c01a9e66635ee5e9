"""The dynamics of the cell world, batched over N copies (Block II).

One implementation serves the single :class:`~shared_autonomy.env.FellerBuncherEnv` (N = 1)
and the vector env (N copies in one numpy operation), so both follow the same rules by
construction. Everything that depends only on the layout is precomputed once into
:class:`WorldTables` lookup tables; a step is a handful of array gathers.

>>> from shared_autonomy.env.layout import load_layout
>>> tables = WorldTables.of(load_layout("paper"))
>>> state = WorldState.initial(tables, n=1)
>>> tables.masks[state.cell].tolist()      # at [0, 0]: B leaves the band
[[True, True, True, False]]
>>> events = step_world(tables, state, np.array([2]))   # F to [1, 0], where a tree stands
>>> tables.cells[state.cell].tolist(), events.grabbed.tolist(), state.carried.tolist()
([[1, 0]], [True], [1])
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from shared_autonomy.env.actions import DELTAS, N_ACTIONS, Action
from shared_autonomy.env.layout import Cell, Layout
from shared_autonomy.errors import InvalidActionError

IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]
FloatArray = NDArray[np.float64]

#: Code of "no human action" in the human-action slot of the state.
NO_HUMAN_ACTION = -1


@dataclass(frozen=True, eq=False)
class WorldTables:
    """Layout-derived lookup tables, shared by every copy of a world.

    Cells are indexed row-major (:meth:`Layout.cell_index`). Goal candidates are the
    ``K`` object cells followed by the storage cell (index ``K``).
    """

    layout: Layout
    cells: IntArray
    """``cells[i] = (r, θ)`` of cell index ``i``; shape ``(C, 2)``."""
    next_cell: IntArray
    """``next_cell[i, a]``: index reached by action ``a`` from cell ``i``, or −1 (off the band)."""
    masks: BoolArray
    """``masks[i, a]``: action ``a`` is permissible at cell ``i``."""
    move_time: FloatArray
    """``move_time[i, a]``: duration of option O1 for that move, s (0 where masked)."""
    object_at: IntArray
    """``object_at[i]``: object slot ``k`` standing at cell ``i``, or −1."""
    goal_cells: IntArray
    """Cell index of every goal candidate: objects ``0..K-1``, then storage; shape ``(K+1,)``."""
    goal_distance: IntArray
    """``goal_distance[i, g]``: Manhattan distance from cell ``i`` to goal candidate ``g``."""
    start: int
    storage: int
    cell_tuples: tuple[Cell, ...] = ()
    """``cells`` as plain tuples, for scalar lookups on the per-step path."""
    mask_tuples: tuple[tuple[bool, bool, bool, bool], ...] = ()
    """``masks`` as plain tuples."""
    goal_distance_rows: tuple[tuple[int, ...], ...] = ()
    """``goal_distance`` as plain tuples."""
    goal_tuples: tuple[Cell, ...] = ()
    """The goal candidates' cells ``(r, θ)``: objects, then storage."""
    next_cell_rows: tuple[tuple[int, ...], ...] = ()
    """``next_cell`` as plain tuples."""
    move_time_rows: tuple[tuple[float, ...], ...] = ()
    """``move_time`` as plain tuples."""
    object_slots: tuple[int, ...] = ()
    """``object_at`` as a plain tuple."""

    @property
    def n_objects(self) -> int:
        return len(self.layout.objects)

    @staticmethod
    def of(layout: Layout) -> WorldTables:
        """The tables of ``layout`` (cached: layouts are immutable)."""
        return _tables(layout)


@lru_cache(maxsize=64)
def _tables(layout: Layout) -> WorldTables:
    n = layout.n_cells
    cells = np.array([layout.cell_at(i) for i in range(n)], dtype=np.int64)
    target = cells[:, None, :] + DELTAS[None, :, :]
    inside = (
        (target[..., 0] >= 0)
        & (target[..., 0] < layout.rings)
        & (target[..., 1] >= layout.sectors[0])
        & (target[..., 1] <= layout.sectors[1])
    )
    index = target[..., 0] * layout.n_sectors + (target[..., 1] - layout.sectors[0])
    next_cell = np.where(inside, index, -1).astype(np.int64)
    geometry = layout.geometry
    angular = np.array([geometry.angular_move_time(int(r)) for r in cells[:, 0]])
    move_time = np.zeros((n, N_ACTIONS))
    move_time[:, [Action.L, Action.R]] = angular[:, None]
    move_time[:, [Action.F, Action.B]] = geometry.radial_move_time()
    move_time[~inside] = 0.0
    object_at = np.full(n, -1, dtype=np.int64)
    for k, cell in enumerate(layout.objects):
        object_at[layout.cell_index(cell)] = k
    goal_cells = np.array(
        [layout.cell_index(c) for c in (*layout.objects, layout.storage)], dtype=np.int64
    )
    goal_distance = np.abs(cells[:, None, :] - cells[goal_cells][None, :, :]).sum(-1)
    for array in (cells, next_cell, inside, move_time, object_at, goal_cells, goal_distance):
        array.setflags(write=False)
    return WorldTables(
        layout=layout,
        cells=cells,
        next_cell=next_cell,
        masks=inside,
        move_time=move_time,
        object_at=object_at,
        goal_cells=goal_cells,
        goal_distance=goal_distance,
        start=layout.cell_index(layout.start),
        storage=layout.cell_index(layout.storage),
        cell_tuples=tuple((int(r), int(t)) for r, t in cells),
        mask_tuples=tuple(tuple(bool(m) for m in row) for row in inside),  # type: ignore[misc]
        goal_distance_rows=tuple(tuple(int(d) for d in row) for row in goal_distance),
        goal_tuples=(*layout.objects, layout.storage),
        next_cell_rows=tuple(tuple(row) for row in next_cell.tolist()),
        move_time_rows=tuple(tuple(row) for row in move_time.tolist()),
        object_slots=tuple(object_at.tolist()),
    )


@dataclass(eq=False)
class WorldState:
    """The mutable state of N copies of a world, one row per copy."""

    cell: IntArray
    """Cell index of the end-effector, ``(N,)``."""
    carried: IntArray
    """Objects in the end-effector, ``(N,)``."""
    on_ground: BoolArray
    """``on_ground[n, k]``: object ``k`` still stands at its cell, ``(N, K)``."""
    stored: IntArray
    """Objects unloaded at storage so far, ``(N,)``."""
    steps: IntArray
    """Actions executed this episode, ``(N,)``."""
    elapsed: FloatArray
    """Option time elapsed this episode, s, ``(N,)``."""
    human_action: IntArray
    """Latest human action since the goal space last changed, or −1 (none), ``(N,)``."""

    @staticmethod
    def initial(tables: WorldTables, n: int, start: IntArray | None = None) -> WorldState:
        """N copies at the start of an episode (at the layout's start cell unless given)."""
        cell = np.full(n, tables.start, dtype=np.int64) if start is None else start.copy()
        return WorldState(
            cell=cell,
            carried=np.zeros(n, dtype=np.int64),
            on_ground=np.ones((n, tables.n_objects), dtype=np.bool_),
            stored=np.zeros(n, dtype=np.int64),
            steps=np.zeros(n, dtype=np.int64),
            elapsed=np.zeros(n),
            human_action=np.full(n, NO_HUMAN_ACTION, dtype=np.int64),
        )

    def reset_rows(self, rows: BoolArray, tables: WorldTables, start: IntArray | None) -> None:
        """Put the copies selected by ``rows`` back at the start of an episode."""
        self.cell[rows] = tables.start if start is None else start
        self.carried[rows] = 0
        self.on_ground[rows] = True
        self.stored[rows] = 0
        self.steps[rows] = 0
        self.elapsed[rows] = 0.0
        self.human_action[rows] = NO_HUMAN_ACTION

    def copy(self) -> WorldState:
        """An independent snapshot (used to return the world to ``s`` after an override)."""
        return WorldState(
            cell=self.cell.copy(),
            carried=self.carried.copy(),
            on_ground=self.on_ground.copy(),
            stored=self.stored.copy(),
            steps=self.steps.copy(),
            elapsed=self.elapsed.copy(),
            human_action=self.human_action.copy(),
        )

    def restore(self, snapshot: WorldState) -> None:
        """Overwrite this state, in place, with ``snapshot``."""
        for name in self.__dataclass_fields__:
            getattr(self, name)[...] = getattr(snapshot, name)

    def done(self, tables: WorldTables) -> BoolArray:
        """Copies whose every object is stored."""
        done: BoolArray = self.stored == tables.n_objects
        return done


@dataclass(frozen=True, eq=False)
class StepEvents:
    """What one batched step did, per copy."""

    duration: FloatArray
    """Option time of the step: O1 motion plus any O2 operation, s."""
    grabbed: BoolArray
    unloaded: IntArray
    """Objects unloaded at storage on this step."""
    success: BoolArray
    """The step stored the last object."""
    reward: FloatArray
    """Task reward R1 of the step."""


def check_actions(tables: WorldTables, state: WorldState, actions: IntArray) -> None:
    """Raise, changing nothing, when any action is out of range or masked at its copy's cell."""
    if actions.shape != state.cell.shape:
        raise InvalidActionError(
            f"actions has shape {actions.shape}; expected {state.cell.shape}, one per copy"
        )
    bad_code = (actions < 0) | (actions >= N_ACTIONS)
    if bad_code.any():
        n = int(np.flatnonzero(bad_code)[0])
        raise InvalidActionError(f"action {int(actions[n])} (copy {n}) is outside 0..3")
    masked = ~tables.masks[state.cell, actions]
    if masked.any():
        n = int(np.flatnonzero(masked)[0])
        cell = tables.cells[state.cell[n]].tolist()
        allowed = [Action(int(a)).name for a in np.flatnonzero(tables.masks[state.cell[n]])]
        raise InvalidActionError(
            f"action {Action(int(actions[n])).name} is impermissible at cell {cell} "
            f"(copy {n}): it leaves the band; permissible here: {', '.join(allowed)}"
        )


def step_world(tables: WorldTables, state: WorldState, actions: IntArray) -> StepEvents:
    """Execute one action per copy, in place: move (O1), then grab or unload (O2) on arrival.

    Raises:
        InvalidActionError: an action is masked; the state is left unchanged.
    """
    check_actions(tables, state, actions)
    layout = tables.layout
    duration = tables.move_time[state.cell, actions]
    cell = tables.next_cell[state.cell, actions]
    state.cell[...] = cell

    rows = np.arange(cell.shape[0])
    slot = tables.object_at[cell]
    has_slot = slot >= 0
    slot_or_0 = np.where(has_slot, slot, 0)
    grabbed = has_slot & state.on_ground[rows, slot_or_0] & (state.carried < layout.capacity)
    state.on_ground[rows[grabbed], slot_or_0[grabbed]] = False
    state.carried += grabbed

    unloaded = np.where(cell == tables.storage, state.carried, 0)
    state.carried -= unloaded
    state.stored += unloaded
    success = (unloaded > 0) & (state.stored == tables.n_objects)

    duration = duration + grabbed * layout.durations.grab + (unloaded > 0) * layout.durations.unload
    reward = layout.reward
    r1 = (
        -reward.time_cost * duration
        + reward.grab_bonus * grabbed
        + reward.unload_bonus * unloaded
        + reward.success_bonus * success
    )
    state.steps += 1
    state.elapsed += duration
    # The human's latest action is about the goal they were heading for; once the goal space
    # changes (a grab or an unload starts a new plan) it no longer describes the new goal.
    state.human_action[grabbed | (unloaded > 0)] = NO_HUMAN_ACTION
    return StepEvents(
        duration=duration, grabbed=grabbed, unloaded=unloaded, success=success, reward=r1
    )


class OneStep(NamedTuple):
    """What :func:`step_one` did: :class:`StepEvents` of the single copy, as plain scalars."""

    duration: float
    grabbed: bool
    unloaded: int
    success: bool
    reward: float


def step_one(tables: WorldTables, state: WorldState, action: int) -> OneStep:
    """:func:`step_world` of copy 0 for one action, in plain Python: the same rules and the same
    floating-point operations in the same order, without numpy's per-call cost on one-element
    arrays (the per-step protocol's path; ``tests/env`` checks it against :func:`step_world`).

    Raises:
        InvalidActionError: the action is out of range or masked; the state is left unchanged.
    """
    here = int(state.cell[0])
    action = int(action)
    if not (0 <= action < N_ACTIONS and tables.mask_tuples[here][action]):
        check_actions(tables, state, np.array([action], dtype=np.int64))  # raises, naming it
    layout = tables.layout
    duration = tables.move_time_rows[here][action]
    cell = tables.next_cell_rows[here][action]
    state.cell[0] = cell

    carried = int(state.carried[0])
    slot = tables.object_slots[cell]
    grabbed = slot >= 0 and bool(state.on_ground[0, slot]) and carried < layout.capacity
    if grabbed:
        state.on_ground[0, slot] = False
        carried += 1
    unloaded = carried if cell == tables.storage else 0
    stored = int(state.stored[0]) + unloaded
    state.carried[0] = carried - unloaded
    state.stored[0] = stored
    success = unloaded > 0 and stored == tables.n_objects

    duration = duration + grabbed * layout.durations.grab + (unloaded > 0) * layout.durations.unload
    reward = layout.reward
    r1 = (
        -reward.time_cost * duration
        + reward.grab_bonus * grabbed
        + reward.unload_bonus * unloaded
        + reward.success_bonus * success
    )
    state.steps[0] += 1
    state.elapsed[0] += duration
    if grabbed or unloaded > 0:  # a new plan: see step_world
        state.human_action[0] = NO_HUMAN_ACTION
    return OneStep(duration, grabbed, unloaded, success, r1)


def goal_membership(tables: WorldTables, state: WorldState) -> BoolArray:
    """Which goal candidates form the goal space G of each copy, ``(N, K+1)``.

    G holds the objects still standing when the end-effector is empty, the storage cell when
    it is full or nothing is left standing, and both when it is partly loaded.
    """
    full = state.carried >= tables.layout.capacity
    objects = state.on_ground & ~full[:, None]
    storage = state.carried > 0
    return np.concatenate([objects, storage[:, None]], axis=1)


def goal_members(tables: WorldTables, state: WorldState, row: int = 0) -> list[int]:
    """Goal candidates in G for one copy, in candidate order (the rule of
    :func:`goal_membership`, in plain Python: the per-step decision's fast path)."""
    carried = int(state.carried[row])
    members = []
    if carried < tables.layout.capacity:
        members = [k for k, up in enumerate(state.on_ground[row].tolist()) if up]
    if carried > 0:
        members.append(tables.n_objects)
    return members


def goal_space(tables: WorldTables, state: WorldState, row: int = 0) -> list[Cell]:
    """The goal space G of copy ``row`` as a list of cells ``(r, θ)``."""
    candidates = tables.goal_tuples
    return [candidates[k] for k in goal_members(tables, state, row)]
