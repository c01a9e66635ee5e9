"""What pre-training and the shared PPO have in common: the PPO hyper-parameters, GAE, and
single-threaded BLAS for their small matrices.

Both of the package's PPO loops, pre-training π0 on the batched world
(:mod:`shared_autonomy.pretrain`) and the long-horizon update on one episode with the human in
the loop (:mod:`shared_autonomy.sppo`), read their PPO settings from one dataclass,
:class:`PPOConfig` (as cleanrl keeps one settings object), which their own configs extend, and
compute advantages with the one :func:`gae`.

>>> adv, ret = gae(np.array([1.0, 0.0, 2.0]), np.array([0.5, 0.4, 0.3]),
...                np.array([0.4, 0.3, 0.0]), np.array([False, False, True]),
...                np.array([False, False, False]), gamma=0.9, lam=0.8)
>>> adv.round(3).tolist()    # δ = [0.86, -0.13, 1.7]; A = δ + γλ A_next, γλ = 0.72
[1.648, 1.094, 1.7]
"""

from __future__ import annotations

import math
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shared_autonomy.errors import ConfigError

F64 = NDArray[np.float64]
Bools = NDArray[np.bool_]


@dataclass(frozen=True)
class PPOConfig:
    """PPO's hyper-parameters (paper §3.2 where it gives them, else SB3/cleanrl PPO's)."""

    learning_rate: float = 1e-3
    """Adam step size (paper: 1e-3)."""
    clip_range: float = 0.2
    """PPO clip ε (paper: 0.2)."""
    gamma: float = 0.99
    """Discount γ (paper: 0.99)."""
    gae_lambda: float = 0.95
    """GAE λ (SB3's default)."""
    value_coef: float = 0.5
    """Weight of the value regression in the loss (SB3's default)."""
    entropy_coef: float = 0.01
    """Weight of the entropy bonus (cleanrl's default)."""
    max_grad_norm: float = 0.5
    """Global gradient-norm clip (SB3's default)."""
    adam_eps: float = 1e-5
    """Adam ε (SB3's PPO value)."""

    def __post_init__(self) -> None:
        checks: list[tuple[str, bool, str]] = [
            ("learning_rate", self.learning_rate > 0, "a finite positive number"),
            ("clip_range", 0 < self.clip_range < 1, "in (0, 1)"),
            ("gamma", 0 <= self.gamma <= 1, "in [0, 1]"),
            ("gae_lambda", 0 <= self.gae_lambda <= 1, "in [0, 1]"),
            ("value_coef", self.value_coef >= 0, ">= 0"),
            ("entropy_coef", self.entropy_coef >= 0, ">= 0"),
            ("max_grad_norm", self.max_grad_norm > 0, "positive (math.inf disables)"),
            ("adam_eps", self.adam_eps > 0, "positive"),
        ]
        for name, ok, rule in checks:
            value = getattr(self, name)
            finite = name == "max_grad_norm" or math.isfinite(value)  # inf disables the clip
            if not ok or not finite or (isinstance(value, float) and math.isnan(value)):
                raise ConfigError(f"{type(self).__name__}.{name} = {value} must be {rule}")


def gae(
    rewards: F64,
    values: F64,
    next_values: F64,
    terminated: Bools,
    truncated: Bools,
    gamma: float,
    lam: float,
    overridden: Bools | None = None,
) -> tuple[F64, F64]:
    """Generalised advantage estimation (Schulman et al., ICLR 2016) along axis 0.

    The arrays are ``(T,)`` for one protocol sequence or ``(T, N)`` for N copies stepped
    together; ``next_values[t]`` is ``V(s'_t)``, the value of the state the step reached (for a
    copy that was reset after step ``t``, the value of its final state).
    ``δ_t = r_t + γ (1 − terminated_t) V(s'_t) − V(s_t)``; executed steps form the chain
    ``A_t = δ_t + γ λ (1 − done_t) A_next``, ``A_next`` the next *executed* step and
    ``done = terminated | truncated``. An ``overridden`` step is a branch off the chain: the
    world returned to ``s`` (``s' = s``) and what followed is credited to the action executed
    instead, so its advantage is its own ``δ_t``. Returns the advantages and the λ-returns
    ``A + V``.
    """
    rewards, values = np.asarray(rewards, np.float64), np.asarray(values, np.float64)
    next_values = np.asarray(next_values, np.float64)
    terminated, truncated = np.asarray(terminated, bool), np.asarray(truncated, bool)
    delta = rewards + np.where(terminated, 0.0, gamma * next_values) - values
    keep = np.where(terminated | truncated, 0.0, gamma * lam)
    branch = None if overridden is None else np.asarray(overridden, bool)
    if delta.ndim == 1:  # one sequence: the chain over Python floats (the same arithmetic)
        advantages = np.array(_chain(delta.tolist(), keep.tolist(), branch), dtype=np.float64)
        return advantages, advantages + values
    advantages = np.empty_like(delta)
    carry = np.zeros(delta.shape[1:])
    for t in range(delta.shape[0] - 1, -1, -1):
        chained = delta[t] + keep[t] * carry
        if branch is None:
            carry = chained
            advantages[t] = chained
        else:
            advantages[t] = np.where(branch[t], delta[t], chained)
            carry = np.where(branch[t], carry, chained)
    return advantages, advantages + values


def _chain(delta: list[float], keep: list[float], branch: Bools | None) -> list[float]:
    """:func:`gae`'s backward recursion along one sequence."""
    branched = [False] * len(delta) if branch is None else branch.tolist()
    advantages = [0.0] * len(delta)
    carry = 0.0
    for t in range(len(delta) - 1, -1, -1):
        if branched[t]:
            advantages[t] = delta[t]
        else:
            carry = delta[t] + keep[t] * carry
            advantages[t] = carry
    return advantages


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


__all__ = ["PPOConfig", "gae", "single_threaded_blas"]
