"""The band's geometry, written once: distance between cells, the cell an action reaches, and
the deviation ``e`` between two actions (paper Algorithm 2, reward term R2).

Cells are ``(r, θ)`` on the polar band; actions move one step (``Action.delta``). The band has no
obstacles, so the shortest-path distance between cells is the Manhattan distance. Each idea comes
in a one-cell form (plain Python, for the per-step paths) and an array form (numpy, broadcast,
for the batched world and the updates); both give the same numbers.

>>> from shared_autonomy.env.actions import Action
>>> manhattan((0, 1), (2, 4)), next_cell((0, 0), Action.L), deviation(Action.L, Action.F)
(5, (0, 1), 0.5)
>>> manhattan_many((0, 1), [(1, 1), (1, 4)]).tolist(), deviations([0, 0, 2], [0, 1, 0]).tolist()
([1, 4], [0.0, 1.0, 0.5])
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shared_autonomy.env.actions import DELTAS

Cell = tuple[int, int]
IntArray = NDArray[np.int64]
FloatArray = NDArray[np.float64]

PERPENDICULAR_DEVIATION = 0.5
"""Deviation ``e`` between perpendicular actions (e.g. L and F); same is 0, opposite 1."""

_DELTAS: tuple[tuple[int, int], ...] = tuple((int(dr), int(dt)) for dr, dt in DELTAS)


def manhattan(a: Cell, b: Cell) -> int:
    """Shortest-path distance ``|Δr| + |Δθ|`` between two cells."""
    return abs(a[0] - b[0]) + abs(a[1] - b[1])


def manhattan_many(a: ArrayLike, b: ArrayLike) -> IntArray:
    """:func:`manhattan` of cell arrays ``(..., 2)``, broadcast."""
    diff = np.asarray(a, dtype=np.int64) - np.asarray(b, dtype=np.int64)
    distance: IntArray = np.abs(diff).sum(axis=-1)
    return distance


def next_cell(cell: Cell, action: int) -> Cell:
    """The cell ``s ⊕ a`` that ``action`` reaches from ``cell`` (not checked against the band)."""
    dr, dt = _DELTAS[action]
    return (cell[0] + dr, cell[1] + dt)


def next_cells(cells: ArrayLike, actions: ArrayLike) -> IntArray:
    """:func:`next_cell` of arrays: cells ``(..., 2)`` and action codes ``(...)``, broadcast."""
    reached: IntArray = np.asarray(cells, dtype=np.int64) + DELTAS[np.asarray(actions)]
    return reached


def deviation(autonomous: int, human: int) -> float:
    """Normalised deviation ``e`` of the autonomous action from the human's: 0, 0.5 or 1."""
    if autonomous == human:
        return 0.0
    if autonomous ^ 1 == human:  # L↔R and F↔B are the code pairs (0, 1) and (2, 3)
        return 1.0
    return PERPENDICULAR_DEVIATION


def deviations(autonomous: ArrayLike, human: ArrayLike) -> FloatArray:
    """:func:`deviation` of action-code arrays, broadcast."""
    a, h = np.asarray(autonomous), np.asarray(human)
    e: FloatArray = np.where(a == h, 0.0, np.where((a ^ 1) == h, 1.0, PERPENDICULAR_DEVIATION))
    return e


__all__ = [
    "PERPENDICULAR_DEVIATION",
    "deviation",
    "deviations",
    "manhattan",
    "manhattan_many",
    "next_cell",
    "next_cells",
]
