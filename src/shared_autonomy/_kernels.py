"""Compiled MLP kernels behind the per-step decision (Block VI) and the update (Block X).

(Over ~400 lines: the kernels share private inlined helpers that numba must see in one module.)

The actor and critic are small MLPs (2 × 64 by default), evaluated on one state per
protocol step and trained on minibatches of five. At that size a numpy call's fixed
overhead (about a microsecond) costs more than its arithmetic, so these loops are compiled
with numba (``cache=True``: the first run writes the machine code next to this file, later
processes load it in milliseconds). The arithmetic is float64 throughout; parameters are
read as stored (float32 for the update, float64 for the decision cache).

A network is a flat parameter vector and a layer table ``layers`` of shape ``(L, 4)``,
int64, one row per linear layer ``(n_in, n_out, weight offset, bias offset)``: the weight
``(n_in, n_out)`` is stored row-major (``x @ W``, torch's ``weight.T``). Hidden layers apply
tanh (or ReLU when ``relu``); the last layer is linear. :func:`layer_table` builds the table.

Kernels:

- :func:`masked_softmax_one`: π(·|s) of one state, the decision path of
  :meth:`shared_autonomy.policy.Policy.probabilities`;
- :func:`minibatch_gradient`: the gradient of the shared-PPO loss on some samples, with the
  hand-written backward pass (equal to torch autograd, see ``tests/test_sppo.py``);
- :func:`run_epoch`: one pass over the samples in minibatches, each a gradient, a global
  norm clip and an Adam step (torch's ``Adam`` update rule).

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

_BETA1, _BETA2 = 0.9, 0.999
"""Adam's moment decay rates (torch's defaults)."""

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


@_inline
def _row_backward(
    theta: Any,
    layers: I64,
    relu: bool,
    x: Any,
    acts: Any,
    g: Any,
    grad: Any,
    up: Any,
    below: Any,
) -> None:
    """Add to ``grad`` one row's gradient of a tower, given ``g`` (the loss gradient on the
    tower's outputs) and ``acts`` as :func:`_row_forward` left them (``up``, ``below``:
    scratch)."""
    n_layers = layers.shape[0]
    for j in range(layers[n_layers - 1, 1]):
        up[j] = g[j]
    col = _total(layers) - layers[n_layers - 1, 1]  # where the last layer's output starts
    for k in range(n_layers - 1, -1, -1):
        n_in, n_out, w_at, b_at = layers[k, 0], layers[k, 1], layers[k, 2], layers[k, 3]
        src = col - n_in  # where this layer's input sits in ``acts`` (k > 0)
        h_in = x if k == 0 else acts[src : src + n_in]
        w = theta[w_at : w_at + n_in * n_out].reshape((n_in, n_out))
        grad_w = grad[w_at : w_at + n_in * n_out].reshape((n_in, n_out))
        grad_b = grad[b_at : b_at + n_out]
        for j in range(n_out):
            grad_b[j] += up[j]
        for i in range(n_in):
            xi = h_in[i]
            for j in range(n_out):
                grad_w[i, j] += xi * up[j]
        if k == 0:
            break
        for i in range(n_in):
            total = 0.0
            for j in range(n_out):
                total += up[j] * w[i, j]
            h = h_in[i]
            if relu:
                below[i] = total if h > 0.0 else 0.0
            else:
                below[i] = total * (1.0 - h * h)
        for i in range(n_in):
            up[i] = below[i]
        col = src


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


@_inline
def _minibatch(
    theta: Any,
    actor: I64,
    critic: I64,
    relu: bool,
    samples: I64,
    obs: Any,
    mask_add: Any,
    action: I64,
    advantage: Any,
    anchor: Any,
    weight: Any,
    target: Any,
    value_weight: Any,
    inv_temperature: float,
    clip_range: float,
    entropy_coef: float,
    value_coef: float,
    grad: Any,
    work: Any,
    acts: Any,
) -> int:
    # Longer than ~60 lines: one compiled loop, forward and backward through both towers,
    # kept in one function so that numba keeps the work arrays in registers and cache.
    n = samples.shape[0]
    grad[:] = 0.0
    n_actions = actor[actor.shape[0] - 1, 1]
    head = _total(actor) - n_actions
    critic_head = _total(critic) - 1
    inp, out, up, below = work[0], work[1], work[2], work[3]
    dl, p, logp = work[4], work[5], work[6]
    x = work[7][: obs.shape[1]]
    scale = entropy_coef * inv_temperature / n
    clipped = 0
    for b in range(n):
        s = samples[b]
        for i in range(obs.shape[1]):
            x[i] = obs[s, i]
        _row_forward(theta, actor, relu, x, acts, inp, out)
        top = -np.inf
        for j in range(n_actions):
            logp[j] = acts[head + j] * inv_temperature + mask_add[s, j]
            top = max(top, logp[j])
        total = 0.0
        for j in range(n_actions):
            logp[j] -= top
            p[j] = math.exp(logp[j])
            total += p[j]
        log_total = math.log(total)
        entropy_row = 0.0
        for j in range(n_actions):
            p[j] /= total
            logp[j] -= log_total
            entropy_row += p[j] * logp[j]
        a = action[s]
        adv = advantage[s]
        ratio = p[a] / anchor[s]
        # The unclipped branch is the minimum unless ρ is outside [1 − ε, 1 + ε] on the
        # side the advantage pushes towards; there the sample gives no gradient.
        live = ratio <= 1.0 + clip_range if adv >= 0.0 else ratio >= 1.0 - clip_range
        if not live:
            clipped += 1
        # d(−w ρ A / n)/d log π(a|s) = −w A ρ / n, and d log π(a|s)/d l_j = 1[j = a] − p_j.
        g = -weight[s] * adv * ratio * inv_temperature / n if live else 0.0
        # Entropy bonus −c·mean(H), H = −Σ p log p: dH/dl_j = −p_j (log p_j + H).
        for j in range(n_actions):
            dl[j] = -g * p[j] + p[j] * (logp[j] - entropy_row) * scale
        dl[a] += g
        _row_backward(theta, actor, relu, x, acts, dl, grad, up, below)
        _row_forward(theta, critic, relu, x, acts, inp, out)
        dl[0] = (acts[critic_head] - target[s]) * value_weight[s] * 2.0 * value_coef / n
        _row_backward(theta, critic, relu, x, acts, dl, grad, up, below)
    return clipped


@_inline
def _workspace(actor: I64, critic: I64, n_in: int) -> tuple[Any, Any]:
    width = max(_width(actor, n_in), _width(critic, n_in))
    return np.empty((8, width)), np.empty(max(_total(actor), _total(critic)))


@_jit
def minibatch_gradient(
    theta: Any,
    actor: I64,
    critic: I64,
    relu: bool,
    samples: I64,
    obs: Any,
    mask_add: Any,
    action: I64,
    advantage: Any,
    anchor: Any,
    weight: Any,
    target: Any,
    value_weight: Any,
    inv_temperature: float,
    clip_range: float,
    entropy_coef: float,
    value_coef: float,
    grad: Any,
) -> int:
    """Write into ``grad`` the gradient of the loss on ``samples`` (indices into the batch
    arrays); return how many of them the clip cut off.

    The loss is ``−mean(w · min(ρA, clip(ρ, 1 − ε, 1 + ε)A)) + c_v mean(m (V − G)²)
    − c_H mean(H)`` with ``ρ = π(a|s) / anchor``, ``π = softmax(logits / T + mask_add)``
    and ``m`` the value weight.
    """
    work, acts = _workspace(actor, critic, obs.shape[1])
    return _minibatch(
        theta, actor, critic, relu, samples, obs, mask_add, action, advantage, anchor,
        weight, target, value_weight, inv_temperature, clip_range, entropy_coef, value_coef,
        grad, work, acts,
    )  # fmt: skip


@_inline
def _adam(
    theta: Any,
    grad: Any,
    m: Any,
    v: Any,
    step: int,
    learning_rate: float,
    eps: float,
    max_grad_norm: float,
) -> bool:
    """Clip ``grad`` to a global norm and take Adam step number ``step`` (from 1) on
    ``theta``; False, and nothing changed, if the gradient is not finite. The moments are
    float32, as torch keeps them for float32 parameters."""
    sq = 0.0
    for i in range(grad.shape[0]):
        sq += grad[i] * grad[i]
    if not math.isfinite(sq):
        return False
    norm = math.sqrt(sq)
    scale = np.float32(max_grad_norm / (norm + 1e-6) if norm > max_grad_norm else 1.0)
    b1, b2 = np.float32(_BETA1), np.float32(_BETA2)
    c1, c2 = np.float32(1.0 - _BETA1), np.float32(1.0 - _BETA2)
    rate = np.float32(learning_rate / (1.0 - _BETA1**step))
    inv_root_bias2 = np.float32(1.0 / math.sqrt(1.0 - _BETA2**step))
    eps32 = np.float32(eps)
    for i in range(theta.shape[0]):
        gi = np.float32(grad[i]) * scale
        m[i] = b1 * m[i] + c1 * gi
        v[i] = b2 * v[i] + c2 * gi * gi
    for i in range(theta.shape[0]):
        theta[i] -= rate * m[i] / (math.sqrt(v[i]) * inv_root_bias2 + eps32)
    return True


@_jit
def adam_step(
    theta: Any,
    grad: Any,
    m: Any,
    v: Any,
    step: int,
    learning_rate: float,
    eps: float,
    max_grad_norm: float,
) -> bool:
    """:func:`_adam` on its own (float32 ``theta``, ``m``, ``v``; float64 ``grad``)."""
    return _adam(theta, grad, m, v, step, learning_rate, eps, max_grad_norm)


@_jit
def run_epoch(
    theta: Any,
    grad: Any,
    m: Any,
    v: Any,
    step: int,
    actor: I64,
    critic: I64,
    relu: bool,
    order: I64,
    minibatch_size: int,
    obs: Any,
    mask_add: Any,
    action: I64,
    advantage: Any,
    anchor: Any,
    weight: Any,
    target: Any,
    value_weight: Any,
    inv_temperature: float,
    clip_range: float,
    entropy_coef: float,
    value_coef: float,
    learning_rate: float,
    eps: float,
    max_grad_norm: float,
) -> tuple[int, int, float]:
    """One pass over the samples in ``order``, minibatch by minibatch: the gradient of
    :func:`minibatch_gradient`, then an Adam step (number ``step + 1`` onwards).

    Returns ``(steps taken, steps failed, summed clip fraction)``; ``steps failed`` is 1
    when a gradient was not finite (the pass stops there, that step not taken).
    """
    work, acts = _workspace(actor, critic, obs.shape[1])
    n = order.shape[0]
    steps = 0
    clipped = 0.0
    for lo in range(0, n, minibatch_size):
        samples = order[lo : min(lo + minibatch_size, n)]
        cut = _minibatch(
            theta, actor, critic, relu, samples, obs, mask_add, action, advantage, anchor,
            weight, target, value_weight, inv_temperature, clip_range, entropy_coef,
            value_coef, grad, work, acts,
        )  # fmt: skip
        if not _adam(theta, grad, m, v, step + steps + 1, learning_rate, eps, max_grad_norm):
            return steps, 1, clipped
        clipped += cut / samples.shape[0]
        steps += 1
    return steps, 0, clipped
