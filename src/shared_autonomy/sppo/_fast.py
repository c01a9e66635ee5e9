"""Compiled minibatch steps of the long-horizon update: forward and hand-written backward pass
of the actor and critic on a whole minibatch at once, the global norm clip and Adam.

The networks are the flat parameter vector and layer tables of :mod:`shared_autonomy._kernels`
(rows ``(n_in, n_out, weight offset, bias offset)``, weights row-major, ``x @ W``). A minibatch
goes through each layer together: the parameters stay the same within a minibatch, so each
weight row is read once for all of its samples, and a layer's gradient is summed in a small
block that stays in cache; the terms of zero inputs (most of an encoded observation) are
skipped where that is exact. Every sum runs in the order of a sample-by-sample pass (each
output from its bias in input order; each gradient from 0 in sample order), so the result
is the same to the bit as one sample at a time.

Compiled with ``cache=True``: the machine code is written beside this file on the first run
and loaded by later processes. The helpers the kernels inline are all in this module, since
numba's cache does not see changes to another module's functions.

>>> import numpy as np
>>> from shared_autonomy._kernels import layer_table
>>> actor, critic = layer_table([(2, 3), (3, 4)]), layer_table([(2, 1)], 25)
>>> theta, grad = np.zeros(28, dtype=np.float32), np.zeros(28)
>>> m, v = np.zeros(28, dtype=np.float32), np.zeros(28, dtype=np.float32)
>>> obs, mask_add = np.ones((2, 2), np.float32), np.zeros((2, 4), np.float32)
>>> ones = np.ones(2, np.float32)
>>> run_epoch(theta, grad, m, v, 0, actor, critic, False, np.arange(2), 5, obs, mask_add,
...           np.array([0, 1]), ones, ones / 4, ones, ones, ones, 1.0, 0.2, 0.0, 0.5,
...           1e-3, 1e-5, 0.5)
(1, 0, 0.0)
>>> round(float(theta[-1]), 5)  # the critic's bias: one Adam step (lr 1e-3) towards 1
0.001
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shared_autonomy import _kernels

I64 = NDArray[np.int64]

_BETA1, _BETA2 = 0.9, 0.999
"""Adam's moment decay rates (torch's defaults)."""

# The fast-math flags, the jit settings, the activation (tanh or ReLU) and a layer table's
# total width are the decision kernel's, defined once there.
_activate = _kernels._activate
_jit = _kernels._jit
_inline = _kernels._inline
_total = _kernels._total


@_inline
def _forward(theta: Any, layers: I64, relu: bool, acts: Any, n: int) -> None:
    """Rows ``acts[0, :n]`` (the input) through a tower: layer ``k``'s output (after its
    activation) goes to ``acts[k + 1]``."""
    last = layers.shape[0] - 1
    for k in range(layers.shape[0]):
        n_in, n_out, w_at, b_at = layers[k, 0], layers[k, 1], layers[k, 2], layers[k, 3]
        w = theta[w_at : w_at + n_in * n_out].reshape((n_in, n_out))
        bias = theta[b_at : b_at + n_out]
        inp, out = acts[k], acts[k + 1]
        for s in range(n):
            for j in range(n_out):
                out[s, j] = bias[j]
        # Most of an encoded observation is 0 (about 90 % in the paper layout).
        sparse = k == 0 and _zero_terms_vanish(w, bias)
        for i in range(n_in):
            for s in range(n):
                xi = inp[s, i]
                if sparse and xi == 0.0:
                    continue
                for j in range(n_out):
                    out[s, j] += xi * w[i, j]
        if k < last:
            for s in range(n):
                for j in range(n_out):
                    out[s, j] = _activate(out[s, j], relu)


@_inline
def _zero_terms_vanish(w: Any, bias: Any) -> bool:
    """Whether skipping a zero input leaves every output of the layer as it is, bit for
    bit: its weights are finite (``0 · w = ±0``) and no bias is −0 (a sum that starts at +0
    or non-zero never becomes −0, and adding ±0 to it changes nothing)."""
    total = 0.0
    for i in range(w.shape[0]):
        for j in range(w.shape[1]):
            total += w[i, j] * 0.0  # 0 unless some weight is inf or NaN (one vector pass)
    if not math.isfinite(total):
        return False
    for j in range(bias.shape[0]):
        if bias[j] == 0.0 and math.copysign(1.0, bias[j]) < 0.0:
            return False
    return True


@_inline
def _backward(
    theta: Any, layers: I64, relu: bool, acts: Any, up: Any, below: Any, grad: Any, n: int
) -> None:
    """Write into ``grad`` a tower's gradient on the rows of ``acts`` as :func:`_forward`
    left them, given ``up[:n]`` (the loss gradient on the tower's outputs; overwritten, as
    is ``below``).

    A zero input adds nothing to its weights' gradient (they start at +0) and is skipped;
    that is exact while ``up`` is finite, and a non-finite ``up`` makes the layer's bias
    gradient non-finite in any case (the step is refused either way)."""
    for k in range(layers.shape[0] - 1, -1, -1):
        n_in, n_out, w_at, b_at = layers[k, 0], layers[k, 1], layers[k, 2], layers[k, 3]
        w = theta[w_at : w_at + n_in * n_out].reshape((n_in, n_out))
        grad_w = grad[w_at : w_at + n_in * n_out].reshape((n_in, n_out))
        grad_b = grad[b_at : b_at + n_out]
        h_in = acts[k]
        for j in range(n_out):
            grad_b[j] = 0.0
        for s in range(n):
            for j in range(n_out):
                grad_b[j] += up[s, j]
        for i in range(n_in):
            for j in range(n_out):
                grad_w[i, j] = 0.0
            for s in range(n):
                hi = h_in[s, i]
                if hi == 0.0:
                    continue
                for j in range(n_out):
                    grad_w[i, j] += hi * up[s, j]
        if k == 0:
            break
        for i in range(n_in):
            for s in range(n):
                total = 0.0
                for j in range(n_out):
                    total += up[s, j] * w[i, j]
                h = h_in[s, i]
                if relu:
                    below[s, i] = total if h > 0.0 else 0.0
                else:
                    below[s, i] = total * (1.0 - h * h)
        up, below = below, up


@_inline
def _policy_head(
    logits: Any,
    mask_add: Any,
    a: int,
    adv: float,
    anchor: float,
    weight: float,
    inv_temperature: float,
    clip_range: float,
    scale: float,
    n: int,
    p: Any,
    logp: Any,
    dl: Any,
) -> bool:
    """Write into ``dl`` the loss gradient on one sample's logits; True if the clip cut it
    off (``p``, ``logp``: scratch)."""
    n_actions = logits.shape[0]
    top = -np.inf
    for j in range(n_actions):
        logp[j] = logits[j] * inv_temperature + mask_add[j]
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
    ratio = p[a] / anchor
    # The unclipped branch is the minimum unless ρ is outside [1 − ε, 1 + ε] on the side
    # the advantage pushes towards; there the sample gives no gradient.
    live = ratio <= 1.0 + clip_range if adv >= 0.0 else ratio >= 1.0 - clip_range
    # d(−w ρ A / n)/d log π(a|s) = −w A ρ / n, and d log π(a|s)/d l_j = 1[j = a] − p_j.
    g = -weight * adv * ratio * inv_temperature / n if live else 0.0
    # Entropy bonus −c·mean(H), H = −Σ p log p: dH/dl_j = −p_j (log p_j + H).
    for j in range(n_actions):
        dl[j] = -g * p[j] + p[j] * (logp[j] - entropy_row) * scale
    dl[a] += g
    return not live


@_inline
def _workspace(actor: I64, critic: I64, n_in: int, rows: int) -> tuple[Any, ...]:
    width = n_in
    for layers in (actor, critic):
        for k in range(layers.shape[0]):
            width = max(width, layers[k, 1])
    acts_a = np.empty((actor.shape[0] + 1, rows, width))
    acts_c = np.empty((critic.shape[0] + 1, rows, width))
    up, below = np.empty((rows, width)), np.empty((rows, width))
    return acts_a, acts_c, up, below, np.empty((2, width))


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
    work: tuple[Any, ...],
) -> int:
    """The loss gradient on ``samples`` into ``grad``; how many the clip cut off."""
    acts_a, acts_c, up, below, head_work = work
    n = samples.shape[0]
    for b in range(n):
        for i in range(obs.shape[1]):
            acts_a[0, b, i] = acts_c[0, b, i] = obs[samples[b], i]
    _forward(theta, actor, relu, acts_a, n)
    n_actions = actor[actor.shape[0] - 1, 1]
    logits = acts_a[actor.shape[0]]
    scale = entropy_coef * inv_temperature / n
    clipped = 0
    for b in range(n):
        s = samples[b]
        clipped += _policy_head(
            logits[b, :n_actions], mask_add[s], action[s], advantage[s], anchor[s], weight[s],
            inv_temperature, clip_range, scale, n, head_work[0], head_work[1], up[b],
        )  # fmt: skip
    _backward(theta, actor, relu, acts_a, up, below, grad, n)
    _forward(theta, critic, relu, acts_c, n)
    value = acts_c[critic.shape[0]]
    for b in range(n):
        s = samples[b]
        up[b, 0] = (value[b, 0] - target[s]) * value_weight[s] * 2.0 * value_coef / n
    _backward(theta, critic, relu, acts_c, up, below, grad, n)
    return clipped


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
    work = _workspace(actor, critic, obs.shape[1], samples.shape[0])
    return _minibatch(
        theta, actor, critic, relu, samples, obs, mask_add, action, advantage, anchor,
        weight, target, value_weight, inv_temperature, clip_range, entropy_coef, value_coef,
        grad, work,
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
    work = _workspace(actor, critic, obs.shape[1], minibatch_size)
    n = order.shape[0]
    steps = 0
    clipped = 0.0
    for lo in range(0, n, minibatch_size):
        samples = order[lo : min(lo + minibatch_size, n)]
        cut = _minibatch(
            theta, actor, critic, relu, samples, obs, mask_add, action, advantage, anchor,
            weight, target, value_weight, inv_temperature, clip_range, entropy_coef,
            value_coef, grad, work,
        )  # fmt: skip
        if not _adam(theta, grad, m, v, step + steps + 1, learning_rate, eps, max_grad_norm):
            return steps, 1, clipped
        clipped += cut / samples.shape[0]
        steps += 1
    return steps, 0, clipped
