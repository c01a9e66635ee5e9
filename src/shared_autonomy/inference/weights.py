"""What makes the batched and the one-state paths agree to the bit.

Both read their Boltzmann weights ``exp(β · k)`` from one shared table (:func:`weight_table`)
and add in one order, left to right (:func:`fold`, :func:`sum4`; the pure-Python path adds the
same way).

>>> table, listed = weight_table(-2.0, 3)
>>> listed[:2] == [1.0, float(table[1])]
True
>>> fold(np.add, np.array([[1.0, 2.0, 3.0]])).tolist()
[[6.0]]
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from shared_autonomy.inference.checks import FloatArray

#: A distance no cell reaches: marks an action or goal that is ruled out.
FAR = np.iinfo(np.int64).max // 4

_TABLES: dict[float, tuple[FloatArray, list[float]]] = {}


def weight_table(beta: float, needed: int) -> tuple[FloatArray, list[float]]:
    """``exp(β · k)`` for ``k = 0, 1, …`` (at least ``needed`` entries), as array and list.

    Both the numpy and the pure-Python paths read their Boltzmann weights from this one
    table, which is why they agree to the bit. A table only ever grows by appending, so an
    entry never changes once computed.
    """
    entry = _TABLES.get(beta)
    if entry is not None and entry[0].shape[0] >= needed:
        return entry
    old = entry[0] if entry is not None else np.empty(0)
    size = max(64, old.shape[0])
    while size < needed:
        size *= 2
    with np.errstate(over="ignore"):  # β · k below −1.8e308 is −inf, whose exp is exactly 0
        exponents = beta * np.arange(old.shape[0], size, dtype=np.float64)
    table = np.concatenate([old, np.exp(exponents)])
    table.setflags(write=False)
    if len(_TABLES) >= 64:
        _TABLES.clear()
    entry = (table, table.tolist())
    _TABLES[beta] = entry
    return entry


def fold(ufunc: np.ufunc, values: NDArray[Any], axis: int = -1) -> NDArray[Any]:
    """``ufunc`` folded left to right over a short ``axis`` (goals), keeping it as length 1.

    Not ``values.sum(axis)``: numpy's pairwise summation adds more than 8 terms in another
    order than the pure-Python path (breaking their bit-for-bit agreement), and reductions
    over a short last axis are several times slower than this loop of whole-column operations.
    """
    moved = np.moveaxis(values, axis, 0)
    out = moved[0, ...].copy()
    for k in range(1, moved.shape[0]):
        ufunc(out, moved[k, ...], out=out)
    return np.expand_dims(out, axis)


def sum_last(values: FloatArray, axis: int = -1) -> FloatArray:
    """Sum over ``axis`` (length kept as 1), left to right: :func:`fold` of ``np.add``."""
    total: FloatArray = fold(np.add, values, axis)
    return total


def sum4(values: FloatArray) -> FloatArray:
    """Sum over the last axis of length 4, left to right (as the pure-Python path adds)."""
    total: FloatArray = (values[..., 0] + values[..., 1] + values[..., 2] + values[..., 3])[
        ..., None
    ]
    return total
