"""Compiled MLP kernels behind the per-step decision (Block VI).

The actor and critic are small MLPs (2 × 64 by default), evaluated on one state per
protocol step. At that size a numpy call's fixed overhead (about a microsecond) costs more
than its arithmetic, so the loop is compiled with numba (``cache=True``: the first run
writes the machine code next to this file, later processes load it in milliseconds). The
arithmetic is float64 throughout; parameters are read as stored. The long-horizon update's
minibatch kernels are in :mod:`shared_autonomy.sppo._fast`, over the same layer tables.

A network is a flat parameter vector and a layer table ``layers`` of shape ``(L, 4)``,
int64, one row per linear layer ``(n_in, n_out, weight offset, bias offset)``: the weight
``(n_in, n_out)`` is stored row-major (``x @ W``, torch's ``weight.T``). Hidden layers apply
tanh (or ReLU when ``relu``); the last layer is linear. :func:`layer_table` builds the table.

:func:`masked_softmax_one` is π(·|s) of one state, the decision path of
:meth:`shared_autonomy.policy.Policy.probabilities`.

>>> import numpy as np
>>> layers = layer_table([(3, 2), (2, 2)])          # 3 → 2 (tanh) → 2
>>> theta = np.zeros(int(layers[-1, 3] + 2))
>>> masked_softmax_one(theta, layers, False, np.ones(3), np.array([True, False])).tolist()
[1.0, 0.0]
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray

I64 = NDArray[np.int64]

_FAST = {"reassoc", "contract"}
"""Fast-math flags: sums may be reordered (vectorised) and multiply-adds fused. None of the
flags that assume finite values: the update's guard must still see NaN and inf."""

# ``error_model="numpy"``: a float division by zero gives inf/NaN instead of raising, which
# also lets the compiler vectorise divisions.
_jit = njit(cache=True, error_model="numpy", fastmath=_FAST)
_inline = njit(cache=True, error_model="numpy", fastmath=_FAST, inline="always")


def layer_table(shapes: Sequence[tuple[int, int]], start: int = 0) -> I64:
    """The ``(L, 4)`` layer table of consecutive layers ``(n_in, n_out)`` from ``start``."""
    rows, offset = [], start
    for n_in, n_out in shapes:
        rows.append((n_in, n_out, offset, offset + n_in * n_out))
        offset += n_in * n_out + n_out
    return np.array(rows, dtype=np.int64).reshape(-1, 4)


@_inline
def _activate(value: float, relu: bool) -> float:
    if relu:
        return value if value > 0.0 else 0.0
    # tanh = (1 − e)/(1 + e), e = exp(−2|x|): within 4e-16 of libm's tanh (absolute), and
    # about twice as fast.
    e = math.exp(-2.0 * abs(value))
    t = (1.0 - e) / (1.0 + e)
    return t if value >= 0.0 else -t


@_inline
def _width(layers: I64, n_in: int) -> int:
    width = n_in
    for k in range(layers.shape[0]):
        width = max(width, layers[k, 1])
    return width


@_inline
def _total(layers: I64) -> int:
    total = 0
    for k in range(layers.shape[0]):
        total += layers[k, 1]
    return total


@_inline
def _linear_row(theta: Any, w_at: int, b_at: int, n_in: int, n_out: int, x: Any, y: Any) -> None:
    """``y = x @ W + b`` for one row (``W`` row-major at ``theta[w_at:]``)."""
    w = theta[w_at : w_at + n_in * n_out].reshape((n_in, n_out))
    bias = theta[b_at : b_at + n_out]
    for j in range(n_out):
        y[j] = bias[j]
    for i in range(n_in):
        xi = x[i]
        for j in range(n_out):
            y[j] += xi * w[i, j]


@_inline
def _row_forward(
    theta: Any, layers: I64, relu: bool, x: Any, acts: Any, inp: Any, out: Any
) -> None:
    """One row through a tower: layer ``k``'s output (after its activation) goes to
    ``acts[cols_k]``, the columns right after layer ``k − 1``'s (``inp``, ``out``: scratch
    of the widest layer's size)."""
    for i in range(x.shape[0]):
        inp[i] = x[i]
    col = 0
    last = layers.shape[0] - 1
    for k in range(layers.shape[0]):
        n_out = layers[k, 1]
        _linear_row(theta, layers[k, 2], layers[k, 3], layers[k, 0], n_out, inp, out)
        if k < last:
            for j in range(n_out):
                out[j] = _activate(out[j], relu)
        for j in range(n_out):
            acts[col + j] = out[j]
            inp[j] = out[j]
        col += n_out


@_jit
def masked_softmax_one(
    theta: Any, layers: I64, relu: bool, obs: Any, mask: NDArray[np.bool_]
) -> NDArray[np.float64]:
    """``softmax`` of one state's outputs over the entries ``mask`` allows (others: 0)."""
    width = _width(layers, obs.shape[0])
    acts = np.empty(_total(layers))
    inp = np.empty(width)
    out = np.empty(width)
    _row_forward(theta, layers, relu, obs, acts, inp, out)
    n_out = layers[layers.shape[0] - 1, 1]
    head = acts.shape[0] - n_out
    top = -np.inf
    for j in range(n_out):
        if mask[j] and acts[head + j] > top:
            top = acts[head + j]
    probs = np.zeros(n_out)
    total = 0.0
    for j in range(n_out):
        if mask[j]:
            probs[j] = math.exp(acts[head + j] - top)
            total += probs[j]
    for j in range(n_out):
        probs[j] /= total
    return probs
