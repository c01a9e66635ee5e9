"""Shared encoder layer L1 (Block V): the augmented state the policy reads.

Two encoders, chosen by name, both batched over copies and both augmented with the latest
human action or "none" (paper §5.2.1, policy *adapting*: the autonomy acts in series after
the human):

``paper``
    The task-layer state of §5.2.2: the end-effector's cell (one-hot), the number of objects
    carried (as a fraction of the capacity) and the discrete angular distance ``θ_g − θ`` to
    the nearest goal of G (scaled to [−1, 1]); then the human action one-hot (L, R, F, B,
    none).
``rich``
    ``paper`` plus which objects still stand (one flag per object) and the radial distance
    ``r_g − r`` to the nearest goal (scaled to [−1, 1]).

The nearest goal is the member of G at the smallest Manhattan distance; ties go to the
lowest candidate index (objects in layout order, then storage).

>>> from shared_autonomy.env.layout import load_layout
>>> from shared_autonomy.env.world import WorldState, WorldTables
>>> tables = WorldTables.of(load_layout("paper"))
>>> obs = get_encoder("paper").encode(tables, WorldState.initial(tables, n=1))
>>> obs.shape, float(obs[0, tables.start]), obs[0, -5:].tolist()   # at start, no human action
((1, 47), 1.0, [0.0, 0.0, 0.0, 0.0, 1.0])
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from shared_autonomy.env.actions import N_ACTIONS
from shared_autonomy.env.world import WorldState, WorldTables, goal_membership
from shared_autonomy.errors import ConfigError

ObsArray = NDArray[np.float32]
_FAR = np.iinfo(np.int64).max // 4


def nearest_goal(tables: WorldTables, state: WorldState) -> NDArray[np.int64]:
    """Index of the nearest goal candidate in G per copy, or −1 where G is empty."""
    members = goal_membership(tables, state)
    distance = np.where(members, tables.goal_distance[state.cell], _FAR)
    nearest = distance.argmin(axis=1)
    return np.where(members.any(axis=1), nearest, -1)


def _nearest_goal_one(tables: WorldTables, cell: int, carried: int, standing: list[bool]) -> int:
    """:func:`nearest_goal` of a single copy, in plain Python (first minimum on ties)."""
    members = [k for k, up in enumerate(standing) if up] if carried < tables.layout.capacity else []
    if carried > 0:
        members.append(tables.n_objects)
    if not members:
        return -1
    return min(members, key=tables.goal_distance_rows[cell].__getitem__)


def _task_and_human_one(
    tables: WorldTables, row: ObsArray, cell: int, carried: int, standing: list[bool], human: int
) -> tuple[int, int]:
    """:func:`_task_and_human` for one copy (its cell, load, standing flags and human action)
    into the zeroed row ``row`` of shape ``(size,)``; returns the next free column and the
    nearest goal (−1: none)."""
    layout = tables.layout
    n_cells = layout.n_cells
    row[cell] = 1.0
    row[n_cells] = carried / layout.capacity
    goal = _nearest_goal_one(tables, cell, carried, standing)
    if goal >= 0:
        d_theta = tables.goal_tuples[goal][1] - tables.cell_tuples[cell][1]
        row[n_cells + 1] = d_theta / max(layout.n_sectors - 1, 1)
    row[n_cells + 2 + human % (N_ACTIONS + 1)] = 1.0
    return n_cells + 2 + N_ACTIONS + 1, goal


def _task_and_human(tables: WorldTables, state: WorldState, out: ObsArray) -> int:
    """Fill the ``paper`` columns of ``out``; return the next free column."""
    n_cells = tables.layout.n_cells
    rows = np.arange(state.cell.shape[0])
    out[:, :n_cells] = 0.0
    out[rows, state.cell] = 1.0
    col = n_cells
    out[:, col] = state.carried / tables.layout.capacity
    goal = nearest_goal(tables, state)
    goal_cell = tables.goal_cells[np.maximum(goal, 0)]
    d_theta = tables.cells[goal_cell, 1] - tables.cells[state.cell, 1]
    out[:, col + 1] = np.where(goal >= 0, d_theta / max(tables.layout.n_sectors - 1, 1), 0.0)
    col += 2
    human = out[:, col : col + N_ACTIONS + 1]
    human[...] = 0.0
    # Slot N_ACTIONS (the last one) is "none": code -1 wraps to it.
    human[rows, state.human_action % (N_ACTIONS + 1)] = 1.0
    return col + N_ACTIONS + 1


def _paper_one(tables: WorldTables, state: WorldState, row: ObsArray) -> None:
    standing = state.on_ground[0].tolist()
    cell, carried, human = int(state.cell[0]), int(state.carried[0]), int(state.human_action[0])
    _task_and_human_one(tables, row, cell, carried, standing, human)


def _rich_one(tables: WorldTables, state: WorldState, row: ObsArray) -> None:
    standing = state.on_ground[0].tolist()
    cell, carried, human = int(state.cell[0]), int(state.carried[0]), int(state.human_action[0])
    col, goal = _task_and_human_one(tables, row, cell, carried, standing, human)
    for j, up in enumerate(standing):
        if up:  # (the row is zeroed)
            row[col + j] = 1.0
    if goal >= 0:
        d_r = tables.goal_tuples[goal][0] - tables.cell_tuples[cell][0]
        row[col + len(standing)] = d_r / max(tables.layout.rings - 1, 1)


def _paper(tables: WorldTables, state: WorldState, out: ObsArray) -> None:
    _task_and_human(tables, state, out)


def _rich(tables: WorldTables, state: WorldState, out: ObsArray) -> None:
    k = tables.n_objects
    col = _task_and_human(tables, state, out)
    out[:, col : col + k] = state.on_ground
    goal = nearest_goal(tables, state)
    goal_cell = tables.goal_cells[np.maximum(goal, 0)]
    d_rows = tables.cells[goal_cell, 0] - tables.cells[state.cell, 0]
    out[:, col + k] = np.where(goal >= 0, d_rows / max(tables.layout.rings - 1, 1), 0.0)


@dataclass(frozen=True)
class Encoder:
    """A named observation encoder: its width, its bounds and its fill functions, batched
    (``fill``, numpy over the copies) and for one copy (``fill_one``, plain Python; the two
    write the same numbers)."""

    name: str
    extra: Callable[[WorldTables], int]
    fill: Callable[[WorldTables, WorldState, ObsArray], None]
    fill_one: Callable[[WorldTables, WorldState, ObsArray], None]
    """Write copy 0's observation into a zeroed row ``(size,)``."""

    def size(self, tables: WorldTables) -> int:
        """Width of one observation for this layout."""
        return tables.layout.n_cells + 2 + N_ACTIONS + 1 + self.extra(tables)

    def bounds(self, tables: WorldTables) -> tuple[ObsArray, ObsArray]:
        """Elementwise ``(low, high)``: signed distances lie in [−1, 1], the rest in [0, 1]."""
        size = self.size(tables)
        low = np.zeros(size, dtype=np.float32)
        low[tables.layout.n_cells + 1] = -1.0
        if self.name == "rich":
            low[-1] = -1.0
        return low, np.ones(size, dtype=np.float32)

    def encode(
        self, tables: WorldTables, state: WorldState, out: ObsArray | None = None
    ) -> ObsArray:
        """Observations of every copy, ``(N, size)`` float32 (written into ``out`` if given)."""
        if out is None:
            out = np.empty((state.cell.shape[0], self.size(tables)), dtype=np.float32)
        if out.shape[0] == 1:
            out.fill(0.0)
            self.fill_one(tables, state, out[0])
        else:
            self.fill(tables, state, out)
        return out

    def encode_one(self, tables: WorldTables, state: WorldState, size: int = 0) -> ObsArray:
        """The observation of copy 0, ``(size,)`` float32: a row of :meth:`encode` (``size``,
        when given, saves computing :meth:`size` on the per-step path)."""
        row = np.zeros(size or self.size(tables), dtype=np.float32)
        self.fill_one(tables, state, row)
        return row


def _no_extra(tables: WorldTables) -> int:
    return 0


def _rich_extra(tables: WorldTables) -> int:
    return tables.n_objects + 1


ENCODERS: dict[str, Encoder] = {
    "paper": Encoder("paper", _no_extra, _paper, _paper_one),
    "rich": Encoder("rich", _rich_extra, _rich, _rich_one),
}


def get_encoder(name: str) -> Encoder:
    """The encoder called ``name`` (``paper`` or ``rich``)."""
    try:
        return ENCODERS[name]
    except KeyError:
        raise ConfigError(
            f"encoder {name!r} is unknown; choose one of: {', '.join(sorted(ENCODERS))}"
        ) from None
