"""The vectorised operators of pre-training: a hidden target per copy, direct actions toward it
(see :mod:`shared_autonomy.pretrain`)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from shared_autonomy.env.actions import N_ACTIONS
from shared_autonomy.env.world import NO_HUMAN_ACTION, WorldState, WorldTables, goal_membership
from shared_autonomy.planner import actions_toward
from shared_autonomy.pretrain.config import OperatorModelConfig

IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]
FloatArray = NDArray[np.float64]


class VectorOperatorModel:
    """Hidden-goal operators for N copies of the world (see the module docstring)."""

    def __init__(
        self, tables: WorldTables, n: int, config: OperatorModelConfig, rng: np.random.Generator
    ) -> None:
        self.tables = tables
        self.config = config
        self.rng = rng
        self.target = np.zeros(n, dtype=np.int64)
        """Goal candidate index (objects ``0..K-1``, storage ``K``) of each copy."""
        self._rows = np.arange(n)

    def _draw(self, state: WorldState, rows: BoolArray) -> None:
        members = goal_membership(self.tables, state)[rows]
        scores = np.where(members, self.rng.random(members.shape), -1.0)
        self.target[rows] = scores.argmax(axis=1)

    def act(self, state: WorldState, plan_start: BoolArray) -> tuple[IntArray, BoolArray]:
        """Human actions for this step (−1: none) and which copies gave one now."""
        n = self.target.shape[0]
        if plan_start.any():
            self._draw(state, plan_start)
        members = goal_membership(self.tables, state)
        lost = ~members[self._rows, self.target] & members.any(axis=1)
        if lost.any():
            self._draw(state, lost)
        prob = np.where(plan_start, self.config.plan_start_prob, self.config.step_prob)
        fresh = self.rng.random(n) < prob
        goal_cell = self.tables.goal_cells[self.target]
        toward = actions_toward(self.tables, state.cell, goal_cell)
        fresh &= toward.any(axis=1)
        scores = np.where(toward, self.rng.random((n, N_ACTIONS)), -1.0)
        actions = np.where(fresh, scores.argmax(axis=1), NO_HUMAN_ACTION)
        return actions, fresh
