"""The band's geometry: one-cell and array forms agree, and ``e`` is the paper's (Algorithm 2)."""

from __future__ import annotations

import itertools

import numpy as np

from shared_autonomy.env.actions import Action
from shared_autonomy.env.geometry import (
    deviation,
    deviations,
    manhattan,
    manhattan_many,
    next_cell,
    next_cells,
)


def test_deviation_is_zero_same_one_opposite_half_perpendicular() -> None:
    autonomy = np.array([0, 0, 0, 0, 2, 3])
    human = np.array([0, 1, 2, 3, 3, 2])
    assert deviations(autonomy, human).tolist() == [0.0, 1.0, 0.5, 0.5, 1.0, 1.0]
    assert deviation(Action.F, Action.B) == 1.0 == deviation(Action.R, Action.L)


def test_one_cell_and_array_forms_agree() -> None:
    cells = [(r, t) for r in range(3) for t in range(-2, 3)]
    for a, b in itertools.product(cells, repeat=2):
        assert manhattan(a, b) == int(manhattan_many(a, b))
    for cell, action in itertools.product(cells, Action):
        assert next_cell(cell, action) == tuple(next_cells(cell, int(action)).tolist())
        assert next_cell(cell, action) == (cell[0] + action.delta[0], cell[1] + action.delta[1])
    codes = np.array(list(itertools.product(range(4), repeat=2)))
    scalar = [deviation(int(a), int(h)) for a, h in codes]
    assert deviations(codes[:, 0], codes[:, 1]).tolist() == scalar
