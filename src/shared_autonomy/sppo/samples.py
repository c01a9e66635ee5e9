"""The samples of a long-horizon update: the episode's transitions (fresh) and the buffer's
retained ones (re-used), with their ratio anchors, weights, advantages and value targets."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from shared_autonomy.buffer import Retained
from shared_autonomy.errors import ConfigError
from shared_autonomy.policy import Policy
from shared_autonomy.sppo.config import SPPOConfig
from shared_autonomy.transitions import Source, Transition

F32 = NDArray[np.float32]
F64 = NDArray[np.float64]
Floats = NDArray[np.floating[Any]]

_MASKED = -1e30


class UpdateSamples(NamedTuple):
    """The samples of one long-horizon update, one row each (as SB3's ``RolloutBufferSamples``);
    the fields are in the order the compiled kernels take them (``*samples``). Built by
    :func:`update_samples`, every float column is float32; a group of samples before joining
    keeps float64 (the advantage is normalised in float64)."""

    obs: F32
    mask_add: F32
    """0 on permissible actions, −1e30 on masked ones (added to the scaled logits: their
    probability underflows to exactly 0 while ``0 · log p`` stays 0)."""
    action: NDArray[np.int64]
    advantage: Floats
    anchor: Floats
    """Denominator of the ratio: μ (fresh) or π_old(a|s) (re-used)."""
    weight: Floats
    """Weight of the surrogate: 1 (fresh) or ``u · min(c̄, π_old/μ)`` (re-used, ``u`` its
    priority weight)."""
    target: Floats
    value_weight: Floats
    """Weight of the value regression, ``u · m``: ``m`` = 1 where ``target`` is a return of
    ``V(s)``, 0 on overridden samples (their target ``R + γV(s)`` is the value of the
    rejected action, not of the state, so it must not be regressed into ``V_φ``; their
    advantage still uses it); ``u`` = 1 on fresh samples."""

    @property
    def size(self) -> int:
        """The number of samples."""
        return int(self.obs.shape[0])

    @property
    def mask(self) -> NDArray[np.bool_]:
        """Permissible actions ``(N, 4)``."""
        mask: NDArray[np.bool_] = self.mask_add == 0
        return mask


def update_samples(
    config: SPPOConfig,
    policy: Policy,
    episode: Sequence[Transition],
    advantages: F64,
    targets: F64,
    retained: Sequence[Retained],
    priority: F64 | None = None,
) -> UpdateSamples:
    """The samples of an update on ``episode`` (fresh, with its ``advantages`` and λ-return
    ``targets``) and the ``retained`` ones (re-used), ``priority`` their priority weight ``u``
    (default 1); see :mod:`shared_autonomy.sppo` for the ratio's anchor and the weights."""
    cfg = config
    parts: list[UpdateSamples] = []
    if episode:
        parts.append(_fresh(cfg, policy, episode, advantages, targets))
    if retained:
        parts.append(_reused(cfg, policy, retained, priority))
    joined = UpdateSamples(*(np.concatenate(column) for column in zip(*parts, strict=True)))
    adv = joined.advantage
    if cfg.normalize_advantage and adv.size:
        rms = math.sqrt(float(np.mean(adv * adv)))
        if math.isfinite(rms) and rms > 1e-8:
            adv = adv / rms
    return joined._replace(
        obs=joined.obs.astype(np.float32),
        advantage=adv.astype(np.float32),
        anchor=np.maximum(joined.anchor, 1e-12).astype(np.float32),
        weight=joined.weight.astype(np.float32),
        target=joined.target.astype(np.float32),
        value_weight=joined.value_weight.astype(np.float32),
    )


def _fresh(
    cfg: SPPOConfig,
    policy: Policy,
    episode: Sequence[Transition],
    advantages: F64,
    targets: F64,
) -> UpdateSamples:
    obs = stack_obs(episode, "obs")
    mask = np.stack([np.asarray(t.mask, dtype=bool) for t in episode])
    action = np.array([t.action for t in episode], dtype=np.int64)
    mu = np.array([t.behaviour_prob for t in episode], dtype=np.float64)
    if cfg.human_choice_anchor == "policy":
        chosen = _human_chosen(episode)
        if chosen.any():
            pi_old = policy.probabilities(obs, mask)[np.arange(len(episode)), action]
            mu = np.where(chosen, pi_old, mu)
    ones = np.ones(len(episode))
    return _part(obs, mask, action, advantages, mu, ones, targets, _value_weight(episode))


def _reused(
    cfg: SPPOConfig, policy: Policy, retained: Sequence[Retained], priority: F64 | None
) -> UpdateSamples:
    items = [r.transition for r in retained]
    u = np.ones(len(items)) if priority is None else np.asarray(priority, np.float64)
    if u.shape != (len(items),):
        raise ValueError(f"{u.shape[0]} priority weights for {len(items)} samples")
    obs = stack_obs(items, "obs")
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
    advantage = target - values + human_part(cfg, items)
    return _part(obs, mask, action, advantage, pi_old, weight, target, value_weight)


def _part(
    obs: F32,
    mask: NDArray[np.bool_],
    action: NDArray[np.int64],
    advantage: F64,
    anchor: F64,
    weight: F64,
    target: F64,
    value_weight: F64,
) -> UpdateSamples:
    """One group of samples (fresh or re-used), before they are joined and cast."""
    mask_add = np.where(mask, 0.0, _MASKED).astype(np.float32)
    return UpdateSamples(obs, mask_add, action, advantage, anchor, weight, target, value_weight)


def human_part(config: SPPOConfig, transitions: Sequence[Transition]) -> F64:
    """The human's reward terms of each transition, credited to it (0 under ``gae``)."""
    if config.human_credit != "immediate":
        return np.zeros(len(transitions))
    return np.array(
        [0.0 if t.task_reward is None else t.reward - t.task_reward for t in transitions]
    )


def _human_chosen(transitions: Sequence[Transition]) -> NDArray[np.bool_]:
    """Executed actions the person chose: their direct action, or the next best they left."""
    chosen = (Source.HUMAN, Source.NEXT_BEST)
    return np.array([t.source in chosen for t in transitions], dtype=bool)


def _value_weight(transitions: Sequence[Transition]) -> F64:
    return np.array([t.source is not Source.OVERRIDDEN for t in transitions], dtype=np.float64)


def stack_obs(transitions: Sequence[Transition], name: str) -> F32:
    return np.stack([np.asarray(getattr(t, name), dtype=np.float32) for t in transitions])


def check_behaviour(transitions: Sequence[Transition]) -> None:
    for t in transitions:
        mu = float(t.behaviour_prob)
        # NaN is left to the update's non-finite guard (rejected with a warning).
        if math.isfinite(mu) and not 0.0 < mu <= 1.0 + 1e-9:
            raise ConfigError(
                f"transition (LH step {t.lh_step}, step {t.step}) has behaviour_prob = {mu}; "
                "it must be in (0, 1]: the probability the executed action had"
            )
        if not (0 <= int(t.action) < 4) or not bool(np.asarray(t.mask)[int(t.action)]):
            raise ConfigError(
                f"transition (LH step {t.lh_step}, step {t.step}) records action {t.action}, "
                "which its mask forbids"
            )
