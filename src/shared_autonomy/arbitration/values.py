"""Task values the baselines read, from the project's optimal planner
(:mod:`shared_autonomy.planner`).

- ``Q_g(s, a)``, the value of moving with ``a`` and then going straight to goal ``g``: minus the
  option-O1 time of ``a`` and of the fastest path from ``s ⊕ a`` to ``g``
  (:func:`~shared_autonomy.planner.travel_times`, seconds). Hindsight optimisation and policy
  blending's goal-directed prediction use it.
- ``Q(s, a)``, the task's optimal action value: the task reward R1 of ``a`` plus the planner's
  optimal return from the state it reaches (the full step budget left), for the copilot.

Both are precomputed per layout once (tables of a few thousand numbers) and read per decision.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from shared_autonomy.env.layout import Cell, Layout
from shared_autonomy.env.world import WorldTables
from shared_autonomy.planner import optimal_values, state_space_model, travel_times

FloatArray = NDArray[np.float64]


class GoalValues:
    """``Q_g(s, a)`` for every cell ``s``, action ``a`` and goal cell ``g`` of a layout."""

    def __init__(self, layout: Layout) -> None:
        tables = WorldTables.of(layout)
        self.layout = layout
        times = travel_times(tables)
        nxt = tables.next_cell
        safe = np.maximum(nxt, 0)
        # cost[s, a, g] = move time of a + fastest time from s ⊕ a to g; inf where a leaves
        cost = tables.move_time[:, :, None] + times[safe]
        cost = np.where((nxt >= 0)[:, :, None], cost, np.inf)
        self._index = {cell: k for k, cell in enumerate(tables.cell_tuples)}
        # Per decision only four numbers are read: plain lists beat numpy indexing at that size.
        self._rows: list[list[list[float]]] = (-cost).transpose(0, 2, 1).tolist()

    def q(self, cell: Cell, goal: Cell) -> list[float]:
        """``Q_g(s, ·)`` (−seconds; −inf on impermissible actions), in action order."""
        return self._rows[self._index[cell]][self._index[goal]]

    def best(self, cell: Cell, goal: Cell) -> list[float]:
        """The optimal actions toward ``goal``, as a distribution (ties shared)."""
        q = self.q(cell, goal)
        top = max(q) - 1e-9
        hits = [1.0 if v >= top else 0.0 for v in q]
        n = sum(hits)
        return [h / n for h in hits]


class TaskValues:
    """``Q(s, a)`` of the whole task (R1 and the planner's optimal return after ``a``)."""

    def __init__(self, layout: Layout) -> None:
        space = state_space_model(layout)
        self.layout = layout
        values = optimal_values(layout)
        allowed = space.next_state >= 0
        q = np.where(allowed, space.reward + values[np.maximum(space.next_state, 0)], -np.inf)
        self._q: list[list[float]] = q.tolist()
        self._index = {cell: k for k, cell in enumerate(space.tables.cell_tuples)}
        self._objects = {cell: k for k, cell in enumerate(layout.objects)}
        self._k = len(layout.objects)

    def q(self, cell: Cell, carried: int, standing: tuple[Cell, ...]) -> list[float]:
        """``Q(s, ·)`` at the task state (cell, load, objects standing); −inf where the action
        is impermissible."""
        bits = sum(1 << self._objects[c] for c in standing)
        cell_index = self._index[cell]
        row = (cell_index * (self.layout.capacity + 1) + carried) * (1 << self._k) + bits
        return self._q[row]


@lru_cache(maxsize=16)
def goal_values(layout: Layout) -> GoalValues:
    return GoalValues(layout)


@lru_cache(maxsize=16)
def task_values(layout: Layout) -> TaskValues:
    return TaskValues(layout)


__all__ = ["GoalValues", "TaskValues", "goal_values", "task_values"]
