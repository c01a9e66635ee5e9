"""Input checks at the public boundary of the inference, for arrays and for one state.

The array checks (:func:`cells_array`, :func:`probs_array`, …) serve the batched numpy path;
the one-state checks (:func:`cell_tuple`, :func:`goal_tuple`, :func:`prior_list`, …) turn the
per-decision arguments into plain tuples and lists, testing the common case without a call
because they sit on the protocol's per-step path. Every refusal names the argument, the value
and what was expected, and raises :class:`~shared_autonomy.errors.ConfigError` (malformed
input), :class:`~shared_autonomy.errors.LayoutError` (a cell outside the band) or
:class:`~shared_autonomy.errors.InvalidActionError`.

>>> from shared_autonomy.env import load_layout
>>> layout = load_layout("paper")
>>> cell_tuple(layout, [0, 1], "cell"), human_next(layout, (0, 0), "F")
((0, 1), (2, (1, 0)))
>>> goal_tuple(layout, [(1, 1), (1, 1)])
Traceback (most recent call last):
...
shared_autonomy.errors.ConfigError: goals = [[1, 1], [1, 1]] lists a cell twice
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shared_autonomy.env.actions import N_ACTIONS, Action
from shared_autonomy.env.geometry import next_cell
from shared_autonomy.env.layout import Cell, Layout
from shared_autonomy.env.world import WorldTables
from shared_autonomy.errors import ConfigError, InvalidActionError, LayoutError

IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]
FloatArray = NDArray[np.float64]


def check_beta(beta: float) -> float:
    """``beta`` as a float, refused unless finite and ``<= 0``."""
    beta = float(beta)
    if not math.isfinite(beta) or beta > 0:
        raise ConfigError(f"beta = {beta} must be a finite number <= 0 (paper: -2)")
    return beta


def layout_of(band: Layout | WorldTables) -> Layout:
    """The layout of ``band`` (a layout, or the tables built from one)."""
    if isinstance(band, WorldTables):
        return band.layout
    if isinstance(band, Layout):
        return band
    raise ConfigError(
        f"band = {band!r} must be a Layout or WorldTables (load_layout(...) gives one)"
    )


def band_text(layout: Layout) -> str:
    """The band's extent in words, for error messages."""
    return (
        f"layout {layout.name!r} (r in 0..{layout.rings - 1}, "
        f"θ in {layout.sectors[0]}..{layout.sectors[1]})"
    )


def cells_array(value: ArrayLike, name: str) -> IntArray:
    """``value`` as integer cells ``(..., 2)``; integral floats are accepted."""
    array = np.asarray(value)
    if array.ndim == 0 or array.shape[-1] != 2:
        raise ConfigError(f"{name} has shape {array.shape}; expected (..., 2) cells [r, θ]")
    if array.dtype.kind in "iu":
        return array.astype(np.int64, copy=False)
    if array.dtype.kind == "f" and np.all(np.isfinite(array)) and np.all(array == np.round(array)):
        return array.astype(np.int64)
    raise ConfigError(f"{name} must hold integer cell coordinates [r, θ]; got dtype {array.dtype}")


def in_band(layout: Layout, cells: IntArray) -> BoolArray:
    """Which of ``cells`` ``(..., 2)`` lie inside the band, ``(...)``."""
    lo, hi = layout.sectors
    r, t = cells[..., 0], cells[..., 1]
    inside: BoolArray = (r >= 0) & (r < layout.rings) & (t >= lo) & (t <= hi)
    return inside


def check_inside(layout: Layout, cells: IntArray, name: str) -> None:
    """Refuse, naming the first offending index, any of ``cells`` outside the band."""
    inside = in_band(layout, cells)
    if not inside.all():
        where = tuple(int(i) for i in np.argwhere(~inside)[0])
        label = name if not where else f"{name}[{', '.join(map(str, where))}]"
        raise LayoutError(
            f"{label} = {cells[where].tolist()} is outside the band of {band_text(layout)}"
        )


def check_distinct(goals: IntArray, goal_mask: ArrayLike | None = None) -> None:
    """Refuse a goal space ``(..., G, 2)`` that lists a cell twice among its members (those
    ``goal_mask`` ``(..., G)`` selects): the cell's goal would count twice in Eq. 2.

    >>> check_distinct(np.array([[1, 1], [1, 0]]))
    >>> check_distinct(np.array([[1, 1], [1, 1]]))
    Traceback (most recent call last):
    ...
    shared_autonomy.errors.ConfigError: goals = [[1, 1], [1, 1]] lists a cell twice
    """
    if goals.ndim < 2 or goals.shape[-2] < 2:
        return
    same = (goals[..., :, None, 0] == goals[..., None, :, 0]) & (
        goals[..., :, None, 1] == goals[..., None, :, 1]
    )
    n = goals.shape[-2]
    same &= ~np.eye(n, dtype=np.bool_)
    if goal_mask is not None:
        member = np.asarray(goal_mask, dtype=np.bool_)
        same = same & member[..., :, None] & member[..., None, :]
    if same.any():
        where = tuple(int(i) for i in np.argwhere(same)[0][:-2])
        listed = goals[where].tolist()
        label = "goals" if not where else f"goals[{', '.join(map(str, where))}]"
        raise ConfigError(f"{label} = {listed} lists a cell twice")


def probs_array(prior: ArrayLike, name: str = "prior") -> FloatArray:
    """``prior`` as finite, non-negative numbers ``(..., 4)``, one per action."""
    array = np.asarray(prior, dtype=np.float64)
    if array.ndim == 0 or array.shape[-1] != N_ACTIONS:
        raise ConfigError(
            f"{name} has shape {array.shape}; expected (..., {N_ACTIONS}): one probability "
            "per action L, R, F, B"
        )
    if not np.all(np.isfinite(array)) or np.any(array < 0):
        raise ConfigError(f"{name} must hold finite, non-negative probabilities")
    return array


def _plain_list(value: ArrayLike) -> list[Any]:
    """``value`` as a Python list (a scalar as a list of one)."""
    if isinstance(value, list):
        return value
    if isinstance(value, tuple):
        return list(value)
    values: Any = np.asarray(value).tolist()
    return values if isinstance(values, list) else [values]


def prior_list(prior: ArrayLike) -> list[float]:
    """One state's π0 as four finite, non-negative floats."""
    values = _plain_list(prior)
    if len(values) != N_ACTIONS:
        raise ConfigError(
            f"prior has {len(values)} entries; expected {N_ACTIONS}: one per action L, R, F, B"
        )
    out = list(map(float, values))
    # One test for the common case: NaN or +inf anywhere makes the sum fail ``< inf``.
    if not (min(out) >= 0 and out[0] + out[1] + out[2] + out[3] < math.inf):
        for v in out:
            if not (v >= 0 and v != math.inf):
                raise ConfigError(f"prior = {out} must hold finite, non-negative probabilities")
    return out


def mask_list(mask: ArrayLike | None) -> list[bool] | None:
    """One state's extra action mask as four bools (``None`` stays ``None``)."""
    if mask is None:
        return None
    values = _plain_list(mask)
    if len(values) != N_ACTIONS:
        raise ConfigError(f"mask has {len(values)} entries; expected {N_ACTIONS} (L, R, F, B)")
    return list(map(bool, values))


def cell_tuple(layout: Layout, value: Any, name: str) -> Cell:
    """One cell as a tuple of two ints inside the band."""
    # The common case (a tuple of two ints inside the band) is checked without any call:
    # this sits on the per-decision path of the protocol.
    if type(value) is tuple and len(value) == 2:
        r, t = value
        if type(r) is int and type(t) is int and 0 <= r < layout.rings:
            lo, hi = layout.sectors
            if lo <= t <= hi:
                return value
    try:
        r, t = value
        cell = (int(r), int(t))
    except (TypeError, ValueError):
        raise ConfigError(f"{name} = {value!r} must be a cell [r, θ] of two integers") from None
    if cell != (r, t):
        raise ConfigError(f"{name} = {value!r} must be a cell [r, θ] of two integers")
    if not layout.contains(cell):
        raise LayoutError(f"{name} = {list(cell)} is outside the band of {band_text(layout)}")
    return cell


def goal_tuple(layout: Layout, goals: Any, name: str = "goals") -> tuple[Cell, ...]:
    """A goal space as a non-empty tuple of distinct cells inside the band."""
    if isinstance(goals, np.ndarray):
        goals = goals.tolist()
    cells = []
    rings = layout.rings
    lo, hi = layout.sectors
    for k, g in enumerate(goals):
        if type(g) is tuple and len(g) == 2:
            r, t = g
            if type(r) is int and type(t) is int and 0 <= r < rings and lo <= t <= hi:
                cells.append(g)
                continue
        cells.append(cell_tuple(layout, g, f"{name}[{k}]"))
    if not cells:
        raise ConfigError(f"{name} is empty: short-horizon fine-tuning needs at least one goal")
    if len(set(cells)) != len(cells):
        raise ConfigError(f"{name} = {[list(c) for c in cells]} lists a cell twice")
    return tuple(cells)


def human_next(layout: Layout, cell: Cell, human_action: Any) -> tuple[int, Cell]:
    """The code of a direct human action and the cell ``s ⊕ aH`` it reaches (in the band)."""
    if (type(human_action) is int or type(human_action) is Action) and 0 <= human_action < 4:
        code = int(human_action)
    elif isinstance(human_action, str | int | np.integer):
        code = int(
            Action.parse(human_action if isinstance(human_action, str) else int(human_action))
        )
    else:
        raise InvalidActionError(
            f"human action {human_action!r} is not one of L, R, F, B or a code 0..3"
        )
    reached = next_cell(cell, code)
    if not layout.contains(reached):
        raise InvalidActionError(
            f"human action {Action(code).name} is impermissible at cell {list(cell)}: it leaves "
            f"the band of {band_text(layout)}"
        )
    return code, reached
