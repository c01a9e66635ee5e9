"""The engine of the long-horizon update: the policy's actor and critic as one flat float32
parameter vector, a hand-written backward pass and Adam in compiled kernels
(:mod:`shared_autonomy.sppo._fast`), and full-batch loss evaluations in numpy."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from torch import nn

from shared_autonomy._kernels import layer_table
from shared_autonomy.policy import Policy
from shared_autonomy.sppo import _fast
from shared_autonomy.sppo.config import SPPOConfig
from shared_autonomy.sppo.samples import UpdateSamples

F32 = NDArray[np.float32]


def _linears(*nets: nn.Sequential) -> list[list[nn.Linear]]:
    return [[m for m in net if isinstance(m, nn.Linear)] for net in nets]


class Engine:
    """The policy's actor and critic over one flat float32 parameter vector, with Adam.

    The minibatch work (forward, the hand-written backward pass, the norm clip and the Adam
    step) runs in the compiled kernels of :mod:`shared_autonomy.sppo._fast`, one call per pass
    over the samples; the gradients equal torch autograd's. Gradients and Adam moments are
    a float64 flat vector beside the parameters; the Adam moments are float32, as torch keeps
    them.
    """

    def __init__(self, policy: Policy, config: SPPOConfig) -> None:
        self.policy = policy
        self.config = config
        self.inv_temperature = 1.0 / policy.config.temperature
        self.relu = policy.config.activation == "relu"
        actor, critic = _linears(policy.net.actor, policy.net.critic)
        self.actor = layer_table([(m.in_features, m.out_features) for m in actor])
        end = int(self.actor[-1, 3] + self.actor[-1, 1])
        self.critic = layer_table([(m.in_features, m.out_features) for m in critic], end)
        size = int(self.critic[-1, 3] + self.critic[-1, 1])
        self.theta = np.zeros(size, dtype=np.float32)
        self.grad = np.zeros(size)
        self.m = np.zeros(size, dtype=np.float32)
        self.v = np.zeros(size, dtype=np.float32)
        self.step_count = 0
        self._layers: list[list[tuple[F32, F32]]] = []
        """Per tower, each layer's weight ``(in, out)`` and bias as views into θ."""
        for table, modules in ((self.actor, actor), (self.critic, critic)):
            views = [(self.weight(row), self.theta[row[3] : row[3] + row[1]]) for row in table]
            for (weight, bias), module in zip(views, modules, strict=True):
                weight[...] = module.weight.detach().numpy().T
                bias[...] = module.bias.detach().numpy()
            self._layers.append(views)

    def weight(self, row: NDArray[np.int64], flat: NDArray[Any] | None = None) -> NDArray[Any]:
        """The ``(in, out)`` weight of layer ``row`` as a view into ``flat`` (θ by default)."""
        n_in, n_out, at = int(row[0]), int(row[1]), int(row[2])
        return (self.theta if flat is None else flat)[at : at + n_in * n_out].reshape(n_in, n_out)

    def forward(self, obs: F32) -> tuple[F32, F32]:
        """Logits ``(N, 4)`` and values ``(N,)`` on a whole batch (numpy: on hundreds of
        rows, BLAS beats the per-row kernels)."""
        towers = []
        for layers in self._layers:
            x = obs
            for k, (weight, bias) in enumerate(layers):
                x = x @ weight
                x += bias
                if k < len(layers) - 1:
                    x = np.maximum(x, 0.0) if self.relu else np.tanh(x, out=x)
            towers.append(x)
        return towers[0], towers[1][:, 0]

    def gradient(self, batch: UpdateSamples, samples: NDArray[np.int64]) -> float:
        """Write the loss gradient on ``batch[samples]`` into :attr:`grad`; return the share
        of those samples the clip cut off. (Losses are evaluated per epoch, by
        :meth:`evaluate`; a non-finite input shows up as a non-finite gradient.)"""
        cut = _fast.minibatch_gradient(
            self.theta, self.actor, self.critic, self.relu, samples, *batch,
            *self._loss_settings(), self.grad,
        )  # fmt: skip
        return float(cut) / len(samples)

    def epoch(self, batch: UpdateSamples, order: NDArray[np.int64]) -> tuple[int, bool, float]:
        """One pass over ``batch`` in ``order``, in minibatches: ``(steps, ok, summed clip
        fraction)``; ``ok`` is False when a gradient was not finite (the pass stopped)."""
        cfg = self.config
        steps, failed, clipped = _fast.run_epoch(
            self.theta, self.grad, self.m, self.v, self.step_count, self.actor, self.critic,
            self.relu, order, cfg.minibatch_size, *batch, *self._loss_settings(),
            cfg.learning_rate, cfg.adam_eps, cfg.max_grad_norm,
        )  # fmt: skip
        self.step_count += int(steps)
        return int(steps), not failed, float(clipped)

    def _loss_settings(self) -> tuple[float, float, float, float]:
        cfg = self.config
        return self.inv_temperature, cfg.clip_range, cfg.entropy_coef, cfg.value_coef

    def evaluate(self, batch: UpdateSamples) -> tuple[LossTerms, F32]:
        """Full-batch loss terms (no gradient) and log-probabilities ``(N, 4)``."""
        cfg = self.config
        logits, value = self.forward(batch.obs)
        terms = _policy_terms(logits, batch, self.inv_temperature, cfg.clip_range)
        diff = value - batch.target
        value_loss = float(np.dot(diff * batch.value_weight, diff)) / batch.size
        total = terms.policy_loss + cfg.value_coef * value_loss - cfg.entropy_coef * terms.entropy
        return LossTerms(total, terms.policy_loss, value_loss, terms.entropy, 0.0), terms.logp

    def write_back(self) -> None:
        """Copy the flat parameters into the policy's torch modules and refresh its cache."""
        net = self.policy.net
        for layers, modules in zip(self._layers, _linears(net.actor, net.critic), strict=True):
            for (weight, bias), module in zip(layers, modules, strict=True):
                # Through numpy views of the tensors' own memory: no autograd graph is open.
                module.weight.detach().numpy()[...] = weight.T
                module.bias.detach().numpy()[...] = bias
        self.policy.refresh()


@dataclass(frozen=True)
class LossTerms:
    """Full-batch loss terms of one evaluation."""

    total: float
    policy_loss: float
    value_loss: float
    entropy: float
    clipped: float
    """Share of samples whose gradient the clip cut off."""


@dataclass(frozen=True)
class _PolicyTerms:
    policy_loss: float
    entropy: float
    clipped: float
    logp: F32
    """Log-probabilities (masked entries ≈ −1e30: their probability is exactly 0)."""


def _log_softmax(logits: F32, mask_add: F32, inv_temperature: float) -> tuple[F32, F32]:
    """``(p, log p)`` of ``softmax(logits / T)`` over the permissible actions."""
    scaled = logits * inv_temperature
    scaled += mask_add
    scaled -= scaled.max(axis=1, keepdims=True)
    p = np.exp(scaled)
    total = p.sum(axis=1, keepdims=True)
    p /= total
    scaled -= np.log(total)
    return p, scaled


def _policy_terms(
    logits: F32, batch: UpdateSamples, inv_temperature: float, clip_range: float
) -> _PolicyTerms:
    """Clipped-surrogate loss and mean entropy over the whole batch."""
    p, logp = _log_softmax(logits, batch.mask_add, inv_temperature)
    n = logits.shape[0]
    # Masked entries: p = 0 exactly and log p ≈ −1e30 (finite), so p · log p = 0.
    entropy = -float((p * logp).sum()) / n
    ratio = p[np.arange(n), batch.action] / batch.anchor
    clipped = np.minimum(np.maximum(ratio, 1.0 - clip_range), 1.0 + clip_range)
    surrogate = np.minimum(ratio * batch.advantage, clipped * batch.advantage)
    policy_loss = -float(np.dot(batch.weight, surrogate)) / n
    return _PolicyTerms(policy_loss, entropy, 0.0, logp)
