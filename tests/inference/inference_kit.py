"""What the inference tests share: the paper's §7.1 situation and random situations.

The hand-computed cases use that a one-cell move changes the Manhattan distance to a goal by
exactly ±1: with β = −2 an approaching action weighs 1 and a departing one ``q = e^{−4}``
(relative to the nearest successor), so every likelihood is a ratio of 1s and qs.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

from shared_autonomy.env import Layout, load_layout
from shared_autonomy.inference import action_masks

PAPER = load_layout("paper")
PAPER_G = [(1, 1), (1, 0), (1, 4)]
PAPER_PRIOR = [0.142, 0.673, 0.087, 0.098]
Q = math.exp(-4.0)  # weight of a departing move relative to an approaching one, β = −2


@st.composite
def layouts(draw: st.DrawFn) -> Layout:
    rings = draw(st.integers(1, 5))
    lo = draw(st.integers(-6, 3))
    n_sectors = draw(st.integers(1 if rings > 2 else 3, 9))
    cells = [(r, lo + k) for r in range(rings) for k in range(n_sectors)]
    picked = draw(st.permutations(cells))
    n_objects = draw(st.integers(1, min(4, len(cells) - 2)))
    return Layout(
        name="random",
        rings=rings,
        sectors=(lo, lo + n_sectors - 1),
        start=picked[0],
        storage=picked[1],
        objects=tuple(picked[2 : 2 + n_objects]),
    )


class Case(NamedTuple):
    layout: Layout
    cell: tuple[int, int]
    human: int
    goals: list[tuple[int, int]]
    prior: np.ndarray
    beta: float


@st.composite
def situations(draw: st.DrawFn, max_goals: int = 6) -> Case:
    layout = draw(layouts())
    lo, hi = layout.sectors
    cells = [(r, t) for r in range(layout.rings) for t in range(lo, hi + 1)]
    cell = draw(st.sampled_from(cells))
    human = draw(st.sampled_from(np.flatnonzero(action_masks(layout, cell)).tolist()))
    goals = draw(st.lists(st.sampled_from(cells), min_size=1, max_size=max_goals, unique=True))
    prior = np.array(draw(st.lists(st.floats(0.01, 1.0), min_size=4, max_size=4)))
    beta = draw(st.sampled_from([-2.0, -0.5, -5.0, -30.0]))
    return Case(layout, cell, human, goals, prior / prior.sum(), beta)


PROPERTY = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
MODES = st.sampled_from(["argmax", "marginal"])
