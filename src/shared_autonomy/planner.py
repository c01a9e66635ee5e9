"""The optimal plan of a layout: the reference for "solved" and for simulated operators.

The task state is ``(cell, objects carried, which objects still stand)``; the objects stored
follow from it. Every transition is computed by the environment's own batched dynamics
(:func:`~shared_autonomy.env.world.step_world`), with the layout's option durations, so
the planner can never disagree with the world. A finite-horizon dynamic programme over that
state space (``max_steps`` stages, the episode's step limit) gives the exact maximum of the
undiscounted task return R1 and a plan that attains it.

>>> plan = optimal_plan("paper")
>>> plan.steps, round(plan.optimal_return, 4), plan.success
(26, 3.5844, True)
>>> "".join(a.name for a in plan.actions)   # the far tree first, along the fast inner ring
'LLLLFBRRRRRRLLLFBRRRLLFBRR'

Cell-to-cell step distances are Manhattan in the obstacle-free band:

>>> from shared_autonomy.env import WorldTables, load_layout
>>> tables = WorldTables.of(load_layout("paper"))
>>> step_distance(tables, (0, 0), (1, 4))
5
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from shared_autonomy.env.actions import N_ACTIONS, Action
from shared_autonomy.env.layout import Cell, Layout, load_layout
from shared_autonomy.env.world import WorldState, WorldTables, step_world
from shared_autonomy.errors import ConfigError

#: Largest number of objects the exact planner enumerates (``2^K`` standing subsets).
MAX_PLANNER_OBJECTS = 14
PLANNER_BUDGET_BYTES = 2 * 1024**3
"""Most memory the exact planner's tables may take: its transition model (states × actions)
and its finite-horizon value table ((horizon + 1) × states), float64. A layout the
environment plays can still be too big to plan exactly; the planner refuses it up front
instead of running the machine out of memory (pre-training, the simulated operators'
plans and the arbitration baselines' values all need it)."""


@dataclass(frozen=True)
class Plan:
    """An optimal action sequence and what it earns."""

    optimal_return: float
    """Undiscounted task return R1 of the plan (the best achievable within the step limit)."""
    actions: tuple[Action, ...]
    cells: tuple[Cell, ...]
    """Cells visited, starting cell first (``len(actions) + 1`` entries)."""
    duration: float
    """Total option time of the plan, s."""
    success: bool
    """True when the plan stores every object within the step limit."""

    @property
    def steps(self) -> int:
        return len(self.actions)


@dataclass(frozen=True, eq=False)
class _StateSpace:
    tables: WorldTables
    next_state: NDArray[np.int64]
    """``next_state[s, a]``, −1 where ``a`` is masked."""
    reward: NDArray[np.float64]
    duration: NDArray[np.float64]
    terminal: NDArray[np.bool_]
    cell: NDArray[np.int64]


def _index(
    tables: WorldTables,
    cell: NDArray[np.int64],
    carried: NDArray[np.int64],
    standing: NDArray[np.bool_],
) -> NDArray[np.int64]:
    k = tables.n_objects
    bits = (standing.astype(np.int64) << np.arange(k)).sum(axis=1)
    index: NDArray[np.int64] = (cell * (tables.layout.capacity + 1) + carried) * (1 << k) + bits
    return index


def planner_bytes(layout: Layout, horizon: int | None = None) -> int:
    """The exact planner's peak memory for ``layout`` with ``horizon`` stages (default its
    ``task.max_steps``), about: the value table (8 bytes per state and stage) and the
    transition model with the temporaries of building and using it (about 10 entries of 8
    bytes per state and action; measured with ``tracemalloc``, within 10 % on small layouts).

    >>> planner_bytes(load_layout("paper"))  # 40 cells × 2 loads × 2^3 standing, 101 stages
    721920
    """
    states, stages = _sizes(layout, horizon)
    return 8 * states * (10 * N_ACTIONS + stages)


def _sizes(layout: Layout, horizon: int | None) -> tuple[int, int]:
    """The planner's states (cells × loads × standing subsets) and stages (horizon + 1)."""
    states = layout.n_cells * (layout.capacity + 1) * (1 << len(layout.objects))
    return states, (layout.max_steps if horizon is None else horizon) + 1


def _check_budget(layout: Layout, horizon: int | None = None) -> None:
    need = planner_bytes(layout, horizon)
    if need > PLANNER_BUDGET_BYTES:
        states, stages = _sizes(layout, horizon)
        raise ConfigError(
            f"layout {layout.name!r} is too big to plan exactly: its {layout.n_cells} cells × "
            f"{layout.capacity + 1} loads (task.capacity + 1) × 2^{len(layout.objects)} standing "
            f"objects = {states:,} states over {stages:,} stages (task.max_steps + 1) need "
            f"{need / 1024**3:.1f} GiB, beyond the planner's {PLANNER_BUDGET_BYTES / 1024**3:g} "
            "GiB: use fewer objects, a smaller task.capacity or grid, or a lower task.max_steps "
            "(pre-training, the simulated operators and the arbitration baselines plan exactly; "
            "the environment itself plays any valid layout)"
        )


@lru_cache(maxsize=16)
def _state_space(layout: Layout) -> _StateSpace:
    tables = WorldTables.of(layout)
    k, cap = tables.n_objects, layout.capacity
    if k > MAX_PLANNER_OBJECTS:
        raise ConfigError(
            f"optimal_plan enumerates 2^K subsets of objects; layout {layout.name!r} has "
            f"K = {k} > {MAX_PLANNER_OBJECTS}"
        )
    _check_budget(layout)  # every use of the model plans over the episode (the values)
    n_states = layout.n_cells * (cap + 1) * (1 << k)
    s = np.arange(n_states)
    bits = s % (1 << k)
    carried = (s // (1 << k)) % (cap + 1)
    cell = s // ((1 << k) * (cap + 1))
    standing = ((bits[:, None] >> np.arange(k)) & 1).astype(bool)
    stored = k - standing.sum(axis=1) - carried
    valid = stored >= 0
    terminal = valid & (stored == k)
    next_state = np.full((n_states, N_ACTIONS), -1, dtype=np.int64)
    reward = np.zeros((n_states, N_ACTIONS))
    duration = np.zeros((n_states, N_ACTIONS))
    for a in range(N_ACTIONS):
        rows = np.flatnonzero(valid & ~terminal & tables.masks[cell, a])
        state = WorldState.initial(tables, rows.size, start=cell[rows])
        state.carried[...] = carried[rows]
        state.on_ground[...] = standing[rows]
        state.stored[...] = stored[rows]
        events = step_world(tables, state, np.full(rows.size, a, dtype=np.int64))
        next_state[rows, a] = _index(tables, state.cell, state.carried, state.on_ground)
        reward[rows, a] = events.reward
        duration[rows, a] = events.duration
    return _StateSpace(tables, next_state, reward, duration, terminal, cell)


def state_space_model(layout: str | Path | Layout) -> _StateSpace:
    """The planner's enumerated task-state model of ``layout``: ``next_state``, ``reward``
    (R1), ``duration`` and ``terminal`` per state and action (cached)."""
    return _state_space(load_layout(layout))


def state_space_index(layout: str | Path | Layout, state: WorldState) -> NDArray[np.int64]:
    """Row of :func:`state_space_model` of each copy of ``state``."""
    tables = WorldTables.of(load_layout(layout))
    return _index(tables, state.cell, state.carried, state.on_ground)


def _values(space: _StateSpace, horizon: int) -> NDArray[np.float64]:
    """``V[h, s]``: best return from ``s`` with ``h`` steps left (terminal states earn 0)."""
    n = space.next_state.shape[0]
    values = np.zeros((horizon + 1, n))
    allowed = space.next_state >= 0
    safe_next = np.maximum(space.next_state, 0)
    for h in range(1, horizon + 1):
        q = np.where(allowed, space.reward + values[h - 1][safe_next], -np.inf)
        best = q.max(axis=1)
        values[h] = np.where(space.terminal | ~allowed.any(axis=1), 0.0, best)
    return values


@lru_cache(maxsize=64)
def _cached_values(layout: Layout, horizon: int) -> NDArray[np.float64]:
    _check_budget(layout, horizon)
    values = _values(_state_space(layout), horizon)
    values.setflags(write=False)
    return values


def optimal_plan(
    layout: str | Path | Layout,
    start: Cell | None = None,
    max_steps: int | None = None,
) -> Plan:
    """The plan of maximum task return R1 from ``start`` (the layout's start by default).

    ``max_steps`` is the horizon (default: the layout's episode limit). Ties between
    equally good actions go to the lowest action code.
    """
    layout = load_layout(layout)
    tables = WorldTables.of(layout)
    horizon = layout.max_steps if max_steps is None else int(max_steps)
    if horizon < 1:
        raise ConfigError(f"max_steps = {max_steps} must be at least 1")
    space = _state_space(layout)
    values = _cached_values(layout, horizon)
    s = first = _start_index(tables, start)
    actions: list[Action] = []
    cells: list[Cell] = [layout.cell_at(int(space.cell[s]))]
    duration = 0.0
    for h in range(horizon, 0, -1):
        if space.terminal[s]:
            break
        allowed = space.next_state[s] >= 0
        q = np.where(
            allowed, space.reward[s] + values[h - 1][np.maximum(space.next_state[s], 0)], -np.inf
        )
        a = int(np.argmax(q))
        actions.append(Action(a))
        duration += float(space.duration[s, a])
        s = int(space.next_state[s, a])
        cells.append(layout.cell_at(int(space.cell[s])))
    return Plan(
        optimal_return=float(values[horizon][first]),
        actions=tuple(actions),
        cells=tuple(cells),
        duration=duration,
        success=bool(space.terminal[s]),
    )


def _start_index(tables: WorldTables, start: Cell | None) -> int:
    layout = tables.layout
    first = WorldState.initial(
        tables, 1, start=None if start is None else np.array([layout.cell_index(start)])
    )
    return int(_index(tables, first.cell, first.carried, first.on_ground)[0])


def optimal_values(layout: str | Path | Layout) -> NDArray[np.float64]:
    """The optimal task return from every state of :func:`state_space_model` with the layout's
    step budget less one left: what an action's successor is worth (read-only, cached)."""
    layout = load_layout(layout)
    values: NDArray[np.float64] = _cached_values(layout, layout.max_steps)[layout.max_steps - 1]
    return values


def optimal_return(layout: str | Path | Layout, max_steps: int | None = None) -> float:
    """The optimal task return R1 from the layout's start: the "solved" reference."""
    return optimal_plan(layout, max_steps=max_steps).optimal_return


def step_distance(tables: WorldTables, a: Cell, b: Cell) -> int:
    """Fewest steps between two cells: the Manhattan distance (the band has no obstacles)."""
    layout = tables.layout
    layout.cell_index(a)
    layout.cell_index(b)
    return abs(a[0] - b[0]) + abs(a[1] - b[1])


def actions_toward(
    tables: WorldTables, cell: NDArray[np.int64], goal_cell: NDArray[np.int64]
) -> NDArray[np.bool_]:
    """Batched: which permissible actions shorten the step distance from ``cell`` to
    ``goal_cell`` (cell indices, ``(N,)``), ``(N, 4)``; all False where already there."""
    following = tables.next_cell[cell]
    here = np.abs(tables.cells[cell] - tables.cells[goal_cell]).sum(axis=-1)
    there = np.abs(tables.cells[np.maximum(following, 0)] - tables.cells[goal_cell][:, None]).sum(
        axis=-1
    )
    toward: NDArray[np.bool_] = (following >= 0) & (there < here[:, None])
    return toward


def travel_times(tables: WorldTables) -> NDArray[np.float64]:
    """All-pairs shortest option-O1 time between cells, s, ``(C, C)`` (Floyd–Warshall).

    Angular moves are faster on inner rings, so the fastest path is not always a
    Manhattan-shortest one.
    """
    n = tables.layout.n_cells
    times = np.full((n, n), np.inf)
    np.fill_diagonal(times, 0.0)
    src, act = np.nonzero(tables.masks)
    times[src, tables.next_cell[src, act]] = tables.move_time[src, act]
    for k in range(n):
        np.minimum(times, times[:, k : k + 1] + times[k : k + 1, :], out=times)
    return times


def task_states(layout: str | Path | Layout) -> WorldState:
    """Every reachable-in-principle, unfinished task state of a layout as one batch:
    each cell × objects carried × objects standing, with no human action."""
    layout = load_layout(layout)
    space = _state_space(layout)
    tables = space.tables
    k, cap = tables.n_objects, layout.capacity
    s = np.arange(space.next_state.shape[0])
    bits = s % (1 << k)
    carried = (s // (1 << k)) % (cap + 1)
    standing = ((bits[:, None] >> np.arange(k)) & 1).astype(bool)
    stored = k - standing.sum(axis=1) - carried
    keep = (stored >= 0) & ~space.terminal
    state = WorldState.initial(tables, int(keep.sum()), start=space.cell[keep])
    state.carried[...] = carried[keep]
    state.on_ground[...] = standing[keep]
    state.stored[...] = stored[keep]
    return state


def optimal_actions(layout: str | Path | Layout, tol: float = 1e-9) -> NDArray[np.bool_]:
    """For each state of :func:`task_states` (same order), which actions are optimal
    (Q within ``tol`` of the best, with the layout's full step budget left)."""
    layout = load_layout(layout)
    space = _state_space(layout)
    tables = space.tables
    values = _cached_values(layout, layout.max_steps)
    state = task_states(layout)
    index = _index(tables, state.cell, state.carried, state.on_ground)
    nxt = space.next_state[index]
    q = np.where(
        nxt >= 0, space.reward[index] + values[layout.max_steps - 1][np.maximum(nxt, 0)], -np.inf
    )
    best: NDArray[np.bool_] = q >= q.max(axis=1, keepdims=True) - tol
    return best
