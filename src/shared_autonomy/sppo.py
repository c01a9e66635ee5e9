"""Block X, long-horizon fine-tuning: the shared PPO of Algorithm 1 (lines 1–3, 15–29).

One long-horizon step is one episode (paper §3.3). After it, :meth:`SharedPPO.update` trains
the policy on the shared rollout buffer and returns :class:`UpdateStats`:

1. **Advantages** (line 20) by GAE over the episode in protocol order, from ``V_φ`` and the
   shaped reward ``R`` (Eq. 4). An overridden step has ``next_obs == obs`` (the world
   returned to ``s``) and is followed in the sequence by what was done instead from ``s``.
   The executed steps form the GAE chain; the overridden one is a branch off it whose
   advantage is its one-step ``δ = R + γ V(s) − V(s)``: the future after ``s`` belongs to
   the replacement action, and chaining it through the override would credit the
   overridden action with it (see :func:`gae`). The last step bootstraps from ``V(s')``
   when the episode was truncated, not when it terminated.
2. **Samples**: the episode's transitions (fresh) and the samples retained from earlier
   episodes for the human signal they carry (re-used), see :mod:`shared_autonomy.buffer`.
3. **Clipped surrogate** (line 22), ``L = u · w · min(ρ A, clip(ρ, 1 − ε, 1 + ε) A)``:

   - fresh sample: ``ρ = π_θ(a|s) / μ`` with ``μ`` the stored behaviour probability (the
     probability of the executed action under what chose it: π0, the SHFT posterior, 1 for
     a human direct action), ``w = 1``;
   - re-used sample: its ``μ`` is stale (the policy has changed since), so the ratio is taken
     against the policy at the start of this update, ``ρ = π_θ(a|s) / π_old(a|s)``, and the
     sample is importance-corrected by the truncated weight ``w = min(c̄, π_old(a|s) / μ)``
     (``c̄ = reuse_weight_cap``, 1 by default, as V-trace / Retrace truncate). Before
     truncation ``w ρ = π_θ / μ``: the same objective a fresh sample has, with the trust
     region centred on the current policy. Its advantage is ``G − V_φ(s)``, ``G`` the
     λ-return target stored when its episode was trained on.
   - priority: ``u = 1`` for a fresh sample; a re-used one weighs its normalised priority
     ``u = (p / max p) ** α``, the maximum taken over the retained samples
     (:meth:`SharedRolloutBuffer.priority_weights`): the priorities of prioritized
     experience replay (Schaul et al. 2016), used as PTR-PPO replays old trajectories by
     priority under truncated importance weights (Liang et al. 2021). Both papers sample by
     priority; with every sample used in every epoch we weight instead, which is that
     sampling's expectation. ``u`` multiplies the truncated weight ``w``; ``α = 0`` gives
     ``u = 1`` and the unweighted loss exactly.
4. **Value regression** (line 25) ``mean(u · m · (V_φ(s) − G)²)`` (``m`` = 0 on overridden
   samples, see :class:`_Batch`) and an **entropy bonus**. The value regression is weighted
   by priority too, as sampling by priority would weight it: a re-used target ``G`` was
   computed under an older policy and ``V_φ``, and ageing lowers its pull on ``V_φ`` as it
   lowers its pull on π. (The truncated weight ``w`` stays off the value loss, as before.)
5. **Epochs until converged**: after each pass over the samples in minibatches of 5, stop
   when the exact KL(π_old ‖ π_θ) over the samples exceeds ``target_kl`` or the full-batch
   loss improved by less than ``plateau_tol`` (relative), at most ``max_epochs`` passes.
6. **Safety**: a non-finite loss, gradient or parameter rejects the whole update (with an
   :class:`UpdateRejectedWarning`); the policy stays bit-identical to before.

The per-minibatch work runs on a small engine of its own rather than torch autograd: flat
float32 parameters and a hand-written backward pass, compiled with numba
(:mod:`shared_autonomy._kernels`), one call per pass for every minibatch's gradient, norm
clip and Adam step. With minibatches of 5 the cost of autograd is dispatch, not arithmetic;
the engine is about 18× faster on the same steps (an update of 330 samples in about 20 ms,
see ``bench/update_latency.py``). Its gradients equal torch autograd's on the same loss
(checked in ``tests/test_sppo.py``); full-batch evaluations (KL, loss, values) use numpy.
Each update starts
a fresh Adam state: the policy may be swapped or reloaded between long-horizon steps.
Advantages are divided by their root mean square (``normalize_advantage``), not centred.

>>> import numpy as np
>>> adv, ret = gae(np.array([1.0, 0.0, 2.0]), np.array([0.5, 0.4, 0.3]),
...                np.array([0.4, 0.3, 9.9]), np.array([False, False, True]),
...                np.array([False, False, False]), gamma=0.9, lam=0.5)
>>> adv.round(5).tolist(), ret.round(5).tolist()
([1.14575, 0.635, 1.7], [1.64575, 1.035, 2.0])
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Mapping, Sequence
from contextlib import AbstractContextManager, nullcontext
from dataclasses import asdict, dataclass
from functools import lru_cache
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray
from torch import nn

from shared_autonomy import _kernels
from shared_autonomy._kernels import layer_table
from shared_autonomy.buffer import Retained, SharedRolloutBuffer
from shared_autonomy.errors import ConfigError
from shared_autonomy.policy import Policy
from shared_autonomy.transitions import Source, Transition

F32 = NDArray[np.float32]
F64 = NDArray[np.float64]

_MASKED = -1e30


@lru_cache(maxsize=1)
def _blas_controller() -> Any:
    try:
        from threadpoolctl import ThreadpoolController
    except ImportError:  # optional: only the speed of large batches depends on it
        return None
    return ThreadpoolController()


def single_threaded_blas() -> AbstractContextManager[Any]:
    """Limit BLAS to one thread: the update's matrices are tiny, and a multi-threaded BLAS
    on a busy machine spends far longer synchronising threads than multiplying."""
    controller = _blas_controller()
    if controller is None:
        return nullcontext()
    return controller.limit(limits=1, user_api="blas")  # type: ignore[no-any-return]


class UpdateRejectedWarning(RuntimeWarning):
    """A long-horizon update met a non-finite value and was rejected."""


def _whole(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


@dataclass(frozen=True)
class SPPOConfig:
    """Settings of the shared PPO (defaults: paper §3.2, else SB3/cleanrl PPO's)."""

    minibatch_size: int = 5
    """Samples per gradient step (paper: batch size 5)."""
    learning_rate: float = 1e-3
    """Adam step size (paper: 1e-3)."""
    clip_range: float = 0.2
    """PPO clip ε (paper: 0.2)."""
    gamma: float = 0.99
    """Discount γ (paper: 0.99)."""
    gae_lambda: float = 0.95
    """GAE λ of the task term (SB3's default)."""
    human_credit: str = "immediate"
    """How the human's reward terms (``c2 R2 + c3 R3 + c4 R4``) are credited: ``immediate``
    adds them to the advantage of the action they judged, and GAE with ``V_φ`` runs over the
    task term ``c1 R1`` alone (the critic learns the task's value); ``gae`` runs GAE over the
    whole reward ``R`` (the critic learns its value). Why ``immediate``: a rating or an
    override is a judgement of the action just shown, not a reward the world pays later;
    people's evaluative feedback is best taken as myopic credit (TAMER: Knox & Stone, K-CAP
    2009; COACH, which reads feedback as the advantage: MacGlashan et al., ICML 2017), and
    under GAE each ±8 rating would be smeared over the steps before it, a noise far larger than
    the one signal per step it is."""
    value_coef: float = 0.5
    """Weight of the value regression in the loss (SB3's default)."""
    entropy_coef: float = 0.01
    """Weight of the entropy bonus (cleanrl's default; keeps π0 from collapsing on a few
    human samples)."""
    max_epochs: int = 10
    """Cap on passes over the samples per update (SB3's ``n_epochs``)."""
    target_kl: float = 0.02
    """Stop after the pass whose KL(π_old ‖ π_θ), averaged over the samples, exceeds this."""
    human_choice_anchor: str = "policy"
    """The ratio's denominator for an action the person chose (their direct action, or the
    next best they left after overriding): ``policy`` takes π_old(a|s) with weight 1, as for
    an on-policy sample, so that the update raises it by up to the clip range whatever π0
    thought of it; ``behaviour`` takes its stored behaviour probability (1 for a direct
    action, the renormalised probability for a next best), which makes the ratio π_θ(a|s)
    itself: an action π0 found unlikely then moves in proportion to that small probability,
    and ten episodes of corrections barely move it."""
    kl_backtrack: bool = True
    """After the pass that overshoots ``target_kl``, scale that pass's step back by halves until
    the KL is within it (TRPO's backtracking line search; Schulman et al., ICML 2015). One
    pass is N/5 Adam steps, and on the ~40 samples of one episode the first pass alone
    overshoots 0.02 two- to four-fold, so without it ``target_kl`` would bound nothing."""
    plateau_tol: float = 0.001
    """Stop when a pass lowers the full-batch loss by less than this fraction of it
    (0 disables)."""
    max_grad_norm: float = 0.5
    """Global gradient-norm clip (SB3's default)."""
    normalize_advantage: bool = True
    """Divide advantages by their root mean square (not centred: the sign the human's
    feedback gave a sample is never flipped)."""
    reuse_weight_cap: float = 1.0
    """Truncation c̄ of the importance weight of re-used samples."""
    adam_eps: float = 1e-5
    """Adam ε (SB3's PPO value)."""
    seed: int = 0
    """Seed of the minibatch shuffling (combined with the update count)."""

    def __post_init__(self) -> None:
        checks: list[tuple[str, bool, str]] = [
            (
                "minibatch_size",
                _whole(self.minibatch_size) and self.minibatch_size >= 1,
                "an integer >= 1",
            ),
            ("learning_rate", self.learning_rate > 0, "positive"),
            ("clip_range", 0 < self.clip_range < 1, "in (0, 1)"),
            ("gamma", 0 <= self.gamma <= 1, "in [0, 1]"),
            ("gae_lambda", 0 <= self.gae_lambda <= 1, "in [0, 1]"),
            ("human_credit", self.human_credit in ("immediate", "gae"), "'immediate' or 'gae'"),
            (
                "human_choice_anchor",
                self.human_choice_anchor in ("policy", "behaviour"),
                "'policy' or 'behaviour'",
            ),
            ("value_coef", self.value_coef >= 0, ">= 0"),
            ("entropy_coef", self.entropy_coef >= 0, ">= 0"),
            ("max_epochs", _whole(self.max_epochs) and self.max_epochs >= 1, "an integer >= 1"),
            ("target_kl", self.target_kl > 0, "positive (use math.inf to disable)"),
            ("plateau_tol", self.plateau_tol >= 0, ">= 0 (0 disables)"),
            ("max_grad_norm", self.max_grad_norm > 0, "positive (math.inf disables)"),
            ("reuse_weight_cap", self.reuse_weight_cap > 0, "positive"),
            ("adam_eps", self.adam_eps > 0, "positive"),
        ]
        for name, ok, rule in checks:
            value = getattr(self, name)
            if not ok or (isinstance(value, float) and math.isnan(value)):
                raise ConfigError(f"SPPOConfig.{name} = {value} must be {rule}")


@dataclass(frozen=True)
class UpdateStats:
    """What one long-horizon update did (stored by the study with the episode)."""

    accepted: bool
    """False when a non-finite value rejected the update (the policy is unchanged)."""
    epochs: int
    gradient_steps: int
    n_samples: int
    n_fresh: int
    n_reused: int
    policy_loss: float
    """Clipped-surrogate loss (negated objective) over all samples after the update."""
    value_loss: float
    entropy: float
    approx_kl: float
    """KL(π_old ‖ π_θ) averaged over the samples (exact, over the 4 actions)."""
    clip_fraction: float
    """Share of sample-gradients cut off by the clip, over all minibatch steps."""
    duration_s: float
    stop_reason: str
    """``target_kl``, ``plateau``, ``max_epochs``, ``no_samples`` or why it was rejected."""

    def as_dict(self) -> dict[str, object]:
        return asdict(self)


def gae(
    rewards: F64,
    values: F64,
    next_values: F64,
    terminated: NDArray[np.bool_],
    truncated: NDArray[np.bool_],
    gamma: float,
    lam: float,
    overridden: NDArray[np.bool_] | None = None,
) -> tuple[F64, F64]:
    """Generalised advantage estimation over one protocol sequence, in order.

    ``δ_t = r_t + γ (1 − terminated_t) V(s'_t) − V(s_t)``. Executed steps form the chain
    ``A_t = δ_t + γ λ (1 − done_t) A_next``, ``A_next`` the next *executed* step and
    ``done = terminated | truncated``. An ``overridden`` step is a branch off the chain: the
    world returned to ``s`` (``s' = s``) and what followed is credited to the action
    executed instead, so its advantage is its own ``δ_t = r_t + γ V(s) − V(s)``.
    Returns the advantages and the λ-returns ``A + V``.
    """
    n = rewards.shape[0]
    branch = np.zeros(n, dtype=bool) if overridden is None else np.asarray(overridden, bool)
    advantages = np.zeros(n)
    carry = 0.0
    for t in range(n - 1, -1, -1):
        bootstrap = 0.0 if terminated[t] else gamma * float(next_values[t])
        delta = float(rewards[t]) + bootstrap - float(values[t])
        if branch[t]:
            advantages[t] = delta
            continue
        done = bool(terminated[t] or truncated[t])
        carry = delta + (0.0 if done else gamma * lam * carry)
        advantages[t] = carry
    return advantages, advantages + values


# --------------------------------------------------------------------------- engine


def _linears(*nets: nn.Sequential) -> list[list[nn.Linear]]:
    return [[m for m in net if isinstance(m, nn.Linear)] for net in nets]


class _Engine:
    """The policy's actor and critic over one flat float32 parameter vector, with Adam.

    The minibatch work (forward, the hand-written backward pass, the norm clip and the Adam
    step) runs in the compiled kernels of :mod:`shared_autonomy._kernels`, one call per pass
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
        for table, modules in ((self.actor, actor), (self.critic, critic)):
            for row, module in zip(table, modules, strict=True):
                self.weight(row)[...] = module.weight.detach().numpy().T
                self.theta[row[3] : row[3] + row[1]] = module.bias.detach().numpy()

    def weight(self, row: NDArray[np.int64], flat: NDArray[Any] | None = None) -> NDArray[Any]:
        """The ``(in, out)`` weight of layer ``row`` as a view into ``flat`` (θ by default)."""
        n_in, n_out, at = int(row[0]), int(row[1]), int(row[2])
        return (self.theta if flat is None else flat)[at : at + n_in * n_out].reshape(n_in, n_out)

    def forward(self, obs: F32) -> tuple[F32, F32]:
        """Logits ``(N, 4)`` and values ``(N,)`` on a whole batch (numpy: on hundreds of
        rows, BLAS beats the per-row kernels)."""
        towers = []
        for table in (self.actor, self.critic):
            x = obs
            for k, row in enumerate(table):
                x = x @ self.weight(row)
                x += self.theta[row[3] : row[3] + row[1]]
                if k < len(table) - 1:
                    x = np.maximum(x, 0.0) if self.relu else np.tanh(x, out=x)
            towers.append(x)
        return towers[0], towers[1][:, 0]

    def gradient(self, batch: _Batch, samples: NDArray[np.int64]) -> float:
        """Write the loss gradient on ``batch[samples]`` into :attr:`grad`; return the share
        of those samples the clip cut off. (Losses are evaluated per epoch, by
        :meth:`evaluate`; a non-finite input shows up as a non-finite gradient.)"""
        cut = _kernels.minibatch_gradient(
            self.theta, self.actor, self.critic, self.relu, samples, *batch.arrays(),
            *self._loss_settings(), self.grad,
        )  # fmt: skip
        return float(cut) / len(samples)

    def epoch(self, batch: _Batch, order: NDArray[np.int64]) -> tuple[int, bool, float]:
        """One pass over ``batch`` in ``order``, in minibatches: ``(steps, ok, summed clip
        fraction)``; ``ok`` is False when a gradient was not finite (the pass stopped)."""
        cfg = self.config
        steps, failed, clipped = _kernels.run_epoch(
            self.theta, self.grad, self.m, self.v, self.step_count, self.actor, self.critic,
            self.relu, order, cfg.minibatch_size, *batch.arrays(), *self._loss_settings(),
            cfg.learning_rate, cfg.adam_eps, cfg.max_grad_norm,
        )  # fmt: skip
        self.step_count += int(steps)
        return int(steps), not failed, float(clipped)

    def _loss_settings(self) -> tuple[float, float, float, float]:
        cfg = self.config
        return self.inv_temperature, cfg.clip_range, cfg.entropy_coef, cfg.value_coef

    def evaluate(self, batch: _Batch) -> tuple[_Terms, F32]:
        """Full-batch loss terms (no gradient) and log-probabilities ``(N, 4)``."""
        cfg = self.config
        logits, value = self.forward(batch.obs)
        terms = _policy_terms(logits, batch, self.inv_temperature, cfg.clip_range)
        diff = value - batch.target
        value_loss = float(np.dot(diff * batch.value_weight, diff)) / len(batch)
        total = terms.policy_loss + cfg.value_coef * value_loss - cfg.entropy_coef * terms.entropy
        return _Terms(total, terms.policy_loss, value_loss, terms.entropy, 0.0), terms.logp

    def write_back(self) -> None:
        """Copy the flat parameters into the policy's torch modules and refresh its cache."""
        net = self.policy.net
        with torch.no_grad():
            for table, modules in zip(
                (self.actor, self.critic), _linears(net.actor, net.critic), strict=True
            ):
                for row, module in zip(table, modules, strict=True):
                    module.weight.copy_(torch.from_numpy(np.ascontiguousarray(self.weight(row).T)))
                    bias = self.theta[row[3] : row[3] + row[1]]
                    module.bias.copy_(torch.from_numpy(bias.copy()))
        self.policy.refresh()


@dataclass(frozen=True, eq=False)
class _Batch:
    obs: F32
    mask: NDArray[np.bool_]
    mask_add: F32
    """0 on permissible actions, −1e30 on masked ones (added to the scaled logits: their
    probability underflows to exactly 0 while ``0 · log p`` stays 0)."""
    action: NDArray[np.int64]
    advantage: F32
    anchor: F32
    """Denominator of the ratio: μ (fresh) or π_old(a|s) (re-used)."""
    weight: F32
    """Weight of the surrogate: 1 (fresh) or ``u · min(c̄, π_old/μ)`` (re-used, ``u`` its
    priority weight)."""
    target: F32
    value_weight: F32
    """Weight of the value regression, ``u · m``: ``m`` = 1 where ``target`` is a return of
    ``V(s)``, 0 on overridden samples (their target ``R + γV(s)`` is the value of the
    rejected action, not of the state, so it must not be regressed into ``V_φ``; their
    advantage still uses it); ``u`` = 1 on fresh samples."""

    def __len__(self) -> int:
        return int(self.obs.shape[0])

    def arrays(self) -> tuple[F32, F32, NDArray[np.int64], F32, F32, F32, F32, F32]:
        """The columns the loss reads, in the kernels' argument order."""
        return (
            self.obs,
            self.mask_add,
            self.action,
            self.advantage,
            self.anchor,
            self.weight,
            self.target,
            self.value_weight,
        )


@dataclass(frozen=True)
class _Terms:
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
    logits: F32, batch: _Batch, inv_temperature: float, clip_range: float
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


# --------------------------------------------------------------------------- the algorithm


def _human_chosen(transitions: Sequence[Transition]) -> NDArray[np.bool_]:
    """Executed actions the person chose: their direct action, or the next best they left."""
    chosen = (Source.HUMAN, Source.NEXT_BEST)
    return np.array([t.source in chosen for t in transitions], dtype=bool)


def _value_weight(transitions: Sequence[Transition]) -> F64:
    return np.array([t.source is not Source.OVERRIDDEN for t in transitions], dtype=np.float64)


def _stack_obs(transitions: Sequence[Transition], name: str) -> F32:
    return np.stack([np.asarray(getattr(t, name), dtype=np.float32) for t in transitions])


def _check_behaviour(transitions: Sequence[Transition]) -> None:
    for t in transitions:
        mu = float(t.behaviour_prob)
        # NaN is left to the update's non-finite guard (rejected with a warning).
        if math.isfinite(mu) and not 0.0 < mu <= 1.0 + 1e-9:
            raise ConfigError(
                f"transition (episode {t.episode}, step {t.step}) has behaviour_prob = {mu}; "
                "it must be in (0, 1]: the probability the executed action had"
            )
        if not (0 <= int(t.action) < 4) or not bool(np.asarray(t.mask)[int(t.action)]):
            raise ConfigError(
                f"transition (episode {t.episode}, step {t.step}) records action {t.action}, "
                "which its mask forbids"
            )


class SharedPPO:
    """The long-horizon fine-tuner (paper Algorithm 1, lines 16–27)."""

    def __init__(self, config: SPPOConfig | None = None) -> None:
        self.config = config if config is not None else SPPOConfig()
        self.updates = 0
        """Long-horizon updates attempted so far (seeds the minibatch shuffling)."""

    def state(self) -> dict[str, Any]:
        """What a resumed study continues from, as JSON-able values: the settings and the
        update count. Nothing else carries over between updates: each starts a fresh Adam
        state and seeds its shuffling from ``(seed, updates)``.

        >>> SharedPPO.from_state(SharedPPO(SPPOConfig(seed=3)).state()).config.seed
        3
        """
        return {"config": asdict(self.config), "updates": self.updates}

    @classmethod
    def from_state(cls, state: Mapping[str, Any]) -> SharedPPO:
        """The shared PPO :meth:`state` describes."""
        sppo = cls(SPPOConfig(**state["config"]))
        sppo.updates = int(state["updates"])
        return sppo

    def advantages(self, policy: Policy, episode: Sequence[Transition]) -> tuple[F64, F64]:
        """Advantages and the critic's λ-return targets of one episode under ``policy``'s
        ``V_φ`` (see :attr:`SPPOConfig.human_credit`)."""
        cfg = self.config
        values = np.asarray(policy.value(_stack_obs(episode, "obs")), dtype=np.float64)
        next_values = np.asarray(policy.value(_stack_obs(episode, "next_obs")), dtype=np.float64)
        human = self._human_part(episode)
        if cfg.human_credit == "immediate":
            rewards = np.array(
                [t.reward if t.task_reward is None else t.task_reward for t in episode],
                dtype=np.float64,
            )
        else:
            rewards = np.array([t.reward for t in episode], dtype=np.float64)
        terminated = np.array([t.terminated for t in episode], dtype=bool)
        truncated = np.array([t.truncated for t in episode], dtype=bool)
        overridden = np.array([t.source is Source.OVERRIDDEN for t in episode], dtype=bool)
        advantages, targets = gae(
            rewards,
            values,
            next_values,
            terminated,
            truncated,
            cfg.gamma,
            cfg.gae_lambda,
            overridden,
        )
        return advantages + human, targets

    def update(
        self,
        policy: Policy,
        buffer: SharedRolloutBuffer,
        episode_transitions: Sequence[Transition] | None = None,
    ) -> UpdateStats:
        """One long-horizon step: train ``policy`` in place on the episode and the buffer.

        ``episode_transitions`` defaults to the buffer's current episode. Afterwards the
        buffer retains the episode's human-in-the-loop samples (see
        :meth:`SharedRolloutBuffer.commit`), also when the update is rejected (their return
        targets then come from the unchanged ``V_φ``; non-finite ones are dropped).
        """
        start = time.perf_counter()
        episode = list(buffer.episode if episode_transitions is None else episode_transitions)
        if episode_transitions is not None and buffer.episode and buffer.episode != episode:
            raise ConfigError(
                "update: episode_transitions differs from the transitions already added to "
                "the buffer's current episode; pass one or the other"
            )
        _check_behaviour(episode)
        retained = list(buffer.retained)
        _check_behaviour([r.transition for r in retained])
        self.updates += 1
        if not episode and not retained:
            buffer.commit(np.zeros(0), episode)
            return _stats(True, "no_samples", 0, 0, 0, 0, None, 0.0, 0.0, start)
        if episode:
            with single_threaded_blas():
                advantages, targets = self.advantages(policy, episode)
        else:
            advantages = targets = np.zeros(0)
        with single_threaded_blas():
            batch = self._batch(
                policy, episode, advantages, targets, retained, buffer.priority_weights()
            )
            stats = self._train(policy, batch, len(episode), len(retained), start)
        buffer.commit(targets, episode)
        return stats

    def _human_part(self, transitions: Sequence[Transition]) -> F64:
        """The human's reward terms of each transition, credited to it (0 under ``gae``)."""
        if self.config.human_credit != "immediate":
            return np.zeros(len(transitions))
        return np.array(
            [0.0 if t.task_reward is None else t.reward - t.task_reward for t in transitions]
        )

    def _batch(
        self,
        policy: Policy,
        episode: Sequence[Transition],
        advantages: F64,
        targets: F64,
        retained: Sequence[Retained],
        priority: F64 | None = None,
    ) -> _Batch:
        """The update's samples; ``priority`` is the retained samples' priority weight
        ``u`` (default 1)."""
        cfg = self.config
        parts = []
        if episode:
            obs = _stack_obs(episode, "obs")
            mask = np.stack([np.asarray(t.mask, dtype=bool) for t in episode])
            action = np.array([t.action for t in episode], dtype=np.int64)
            mu = np.array([t.behaviour_prob for t in episode], dtype=np.float64)
            if cfg.human_choice_anchor == "policy":
                chosen = _human_chosen(episode)
                if chosen.any():
                    pi_old = policy.probabilities(obs, mask)[np.arange(len(episode)), action]
                    mu = np.where(chosen, pi_old, mu)
            parts.append(
                (obs, mask, action, advantages, mu, np.ones(len(episode)), targets,
                 _value_weight(episode))
            )  # fmt: skip
        if retained:
            items = [r.transition for r in retained]
            u = np.ones(len(items)) if priority is None else np.asarray(priority, np.float64)
            if u.shape != (len(items),):
                raise ValueError(f"{u.shape[0]} priority weights for {len(items)} samples")
            obs = _stack_obs(items, "obs")
            mask = np.stack([np.asarray(t.mask, dtype=bool) for t in items])
            action = np.array([t.action for t in items], dtype=np.int64)
            mu = np.array([t.behaviour_prob for t in items], dtype=np.float64)
            target = np.array([r.target for r in retained], dtype=np.float64)
            pi_old = policy.probabilities(obs, mask)[np.arange(len(items)), action]
            values = np.asarray(policy.value(obs), dtype=np.float64)
            weight = np.minimum(cfg.reuse_weight_cap, pi_old / mu)
            if cfg.human_choice_anchor == "policy":
                weight = np.where(_human_chosen(items), 1.0, weight)
            weight = weight * u
            value_weight = _value_weight(items) * u
            advantage = target - values + self._human_part(items)
            parts.append((obs, mask, action, advantage, pi_old, weight, target, value_weight))
        obs, mask, action, adv, anchor, weight, target, value_weight = (
            np.concatenate(column) for column in zip(*parts, strict=True)
        )
        if cfg.normalize_advantage and adv.size:
            rms = math.sqrt(float(np.mean(adv * adv)))
            if math.isfinite(rms) and rms > 1e-8:
                adv = adv / rms
        return _Batch(
            obs=obs.astype(np.float32),
            mask=mask,
            mask_add=np.where(mask, 0.0, _MASKED).astype(np.float32),
            action=action,
            advantage=adv.astype(np.float32),
            anchor=np.maximum(anchor, 1e-12).astype(np.float32),
            weight=weight.astype(np.float32),
            target=target.astype(np.float32),
            value_weight=value_weight.astype(np.float32),
        )

    def _train(
        self, policy: Policy, batch: _Batch, n_fresh: int, n_reused: int, start: float
    ) -> UpdateStats:
        cfg = self.config
        n = len(batch)
        engine = _Engine(policy, cfg)
        rng = np.random.default_rng([cfg.seed, self.updates])
        before, logp_old = engine.evaluate(batch)
        p_old = np.where(batch.mask, np.exp(logp_old), 0.0)
        if not math.isfinite(before.total):
            return self._reject(policy, "non-finite loss", n_fresh, n_reused, start)
        previous = before.total
        epochs = steps = 0
        clipped_sum = 0.0
        reason = "max_epochs"
        kl = 0.0
        after = before
        for _ in range(cfg.max_epochs):
            theta_before = engine.theta.copy()
            taken, ok, clipped = engine.epoch(batch, rng.permutation(n))
            if not ok:
                return self._reject(policy, "non-finite gradient", n_fresh, n_reused, start)
            steps += taken
            clipped_sum += clipped
            epochs += 1
            if not bool(np.isfinite(engine.theta).all()):
                return self._reject(policy, "non-finite parameter", n_fresh, n_reused, start)
            after, logp_new = engine.evaluate(batch)
            if not math.isfinite(after.total):
                return self._reject(policy, "non-finite loss", n_fresh, n_reused, start)
            kl = float(np.mean(np.sum(p_old * (logp_old - logp_new), axis=1)))
            if kl > cfg.target_kl:
                reason = "target_kl"
                if cfg.kl_backtrack:
                    after, kl = self._backtrack(engine, batch, theta_before, p_old, logp_old)
                break
            if cfg.plateau_tol > 0 and previous - after.total < cfg.plateau_tol * abs(previous):
                reason = "plateau"
                break
            previous = after.total
        engine.write_back()
        return UpdateStats(
            accepted=True,
            epochs=epochs,
            gradient_steps=steps,
            n_samples=n,
            n_fresh=n_fresh,
            n_reused=n_reused,
            policy_loss=after.policy_loss,
            value_loss=after.value_loss,
            entropy=after.entropy,
            approx_kl=kl,
            clip_fraction=clipped_sum / max(steps, 1),
            duration_s=time.perf_counter() - start,
            stop_reason=reason,
        )

    def _backtrack(
        self,
        engine: _Engine,
        batch: _Batch,
        theta_before: F32,
        p_old: F64,
        logp_old: F32,
    ) -> tuple[_Terms, float]:
        """Scale the last pass's step back by halves until KL(π_old ‖ π_θ) ≤ target_kl (a
        backtracking line search, as TRPO's); undo the pass if 2⁻¹² of it still overshoots."""
        step = engine.theta - theta_before
        for k in range(1, 13):
            engine.theta[...] = theta_before + np.float32(0.5**k) * step
            terms, logp = engine.evaluate(batch)
            kl = float(np.mean(np.sum(p_old * (logp_old - logp), axis=1)))
            if kl <= self.config.target_kl:
                return terms, kl
        engine.theta[...] = theta_before
        terms, logp = engine.evaluate(batch)
        return terms, float(np.mean(np.sum(p_old * (logp_old - logp), axis=1)))

    def _reject(
        self, policy: Policy, reason: str, n_fresh: int, n_reused: int, start: float
    ) -> UpdateStats:
        warnings.warn(
            f"long-horizon update {self.updates} rejected ({reason}): the policy keeps its last "
            "good weights. Check the episode's rewards and behaviour probabilities for NaN/inf, "
            "or lower SPPOConfig.learning_rate",
            UpdateRejectedWarning,
            stacklevel=3,
        )
        return _stats(False, reason, 0, 0, n_fresh, n_reused, None, 0.0, 0.0, start)


def _stats(
    accepted: bool,
    reason: str,
    epochs: int,
    steps: int,
    n_fresh: int,
    n_reused: int,
    terms: _Terms | None,
    kl: float,
    clip: float,
    start: float,
) -> UpdateStats:
    nan = math.nan
    return UpdateStats(
        accepted=accepted,
        epochs=epochs,
        gradient_steps=steps,
        n_samples=n_fresh + n_reused,
        n_fresh=n_fresh,
        n_reused=n_reused,
        policy_loss=terms.policy_loss if terms else nan,
        value_loss=terms.value_loss if terms else nan,
        entropy=terms.entropy if terms else nan,
        approx_kl=kl if terms else nan,
        clip_fraction=clip,
        duration_s=time.perf_counter() - start,
        stop_reason=reason,
    )
