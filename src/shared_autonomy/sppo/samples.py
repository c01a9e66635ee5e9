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


class Columns(NamedTuple):
    """The fields of some transitions that an update reads, one array each (built once per
    update by :func:`columns`, rather than once per use)."""

    obs: F32
    mask: NDArray[np.bool_]
    action: NDArray[np.int64]
    behaviour_prob: F64
    overridden: NDArray[np.bool_]
    """Source ``overridden``: the action the person stopped."""
    human_chosen: NDArray[np.bool_]
    """Executed actions the person chose: their direct action, or the next best they left."""
    human: F64
    """The human's reward terms, credited to the sample (:func:`human_part`)."""

    @property
    def size(self) -> int:
        return int(self.action.shape[0])


_CHOSEN = (Source.HUMAN, Source.NEXT_BEST)


def columns(config: SPPOConfig, transitions: Sequence[Transition]) -> Columns:
    """The :class:`Columns` of ``transitions``; raises :class:`ConfigError` as
    :func:`check_behaviour` does for a behaviour probability or an action that cannot be."""
    try:
        sources = [t.source for t in transitions]
        mask = np.array([t.mask for t in transitions], dtype=bool)
        cols = Columns(
            obs=stack_obs(transitions, "obs"),
            mask=mask if transitions else np.zeros((0, 4), dtype=bool),
            action=np.array([t.action for t in transitions], dtype=np.int64),
            behaviour_prob=np.array([t.behaviour_prob for t in transitions], dtype=np.float64),
            overridden=np.array([s is Source.OVERRIDDEN for s in sources], dtype=bool),
            human_chosen=np.array([s in _CHOSEN for s in sources], dtype=bool),
            human=human_part(config, transitions),
        )
    except (TypeError, ValueError):
        check_behaviour(transitions)  # names the transition, if one is at fault
        raise
    if not _plausible(cols):
        check_behaviour(transitions)
    return cols


def _plausible(cols: Columns) -> bool:
    """:func:`check_behaviour`'s test on all of ``cols`` at once (False: look closer)."""
    mu, action, mask = cols.behaviour_prob, cols.action, cols.mask
    if mask.shape != (cols.size, 4) or not ((action >= 0) & (action < 4)).all():
        return False
    # NaN passes (it is left to the update's non-finite guard); ±inf is outside (0, 1].
    outside = (mu <= 0.0) | (mu > 1.0 + 1e-9)
    return not outside.any() and bool(mask[np.arange(cols.size), action].all())


def update_samples(
    config: SPPOConfig,
    policy: Policy,
    episode: Sequence[Transition] | Columns,
    advantages: F64,
    targets: F64,
    retained: Sequence[Retained] | Columns,
    priority: F64 | None = None,
    retained_targets: F64 | None = None,
) -> UpdateSamples:
    """The samples of an update on ``episode`` (fresh, with its ``advantages`` and λ-return
    ``targets``) and the ``retained`` ones (re-used), ``priority`` their priority weight ``u``
    (default 1); see :mod:`shared_autonomy.sppo` for the ratio's anchor and the weights.

    Either may be given as its :class:`Columns` instead; retained samples given so need
    their stored return targets as ``retained_targets``."""
    cfg = config
    fresh = episode if isinstance(episode, Columns) else columns(cfg, episode)
    if isinstance(retained, Columns):
        reused = retained
        if retained_targets is None:
            raise ValueError("update_samples: retained Columns need their retained_targets")
        stored = np.asarray(retained_targets, dtype=np.float64)
    else:
        reused = columns(cfg, [r.transition for r in retained])
        stored = np.array([r.target for r in retained], dtype=np.float64)
    parts: list[UpdateSamples] = []
    if fresh.size:
        parts.append(_fresh(cfg, policy, fresh, advantages, targets))
    if reused.size:
        parts.append(_reused(cfg, policy, reused, stored, priority))
    joined = UpdateSamples(*(np.concatenate(column) for column in zip(*parts, strict=True)))
    adv = joined.advantage
    if cfg.normalize_advantage and adv.size:
        rms = math.sqrt(float(np.mean(adv * adv)))
        if math.isfinite(rms) and rms > 1e-8:
            adv = adv / rms
    return joined._replace(
        advantage=adv.astype(np.float32),
        anchor=np.maximum(joined.anchor, 1e-12).astype(np.float32),
        weight=joined.weight.astype(np.float32),
        target=joined.target.astype(np.float32),
        value_weight=joined.value_weight.astype(np.float32),
    )


def _fresh(
    cfg: SPPOConfig, policy: Policy, cols: Columns, advantages: F64, targets: F64
) -> UpdateSamples:
    mu = cols.behaviour_prob
    if cfg.human_choice_anchor == "policy":
        chosen = cols.human_chosen
        if chosen.any():
            pi_old = policy.probabilities(cols.obs, cols.mask)[np.arange(cols.size), cols.action]
            mu = np.where(chosen, pi_old, mu)
    ones = np.ones(cols.size)
    value_weight = (~cols.overridden).astype(np.float64)
    return _part(cols, advantages, mu, ones, targets, value_weight)


def _reused(
    cfg: SPPOConfig, policy: Policy, cols: Columns, target: F64, priority: F64 | None
) -> UpdateSamples:
    n = cols.size
    u = np.ones(n) if priority is None else np.asarray(priority, np.float64)
    if u.shape != (n,):
        raise ValueError(f"{u.shape[0]} priority weights for {n} samples")
    pi_old = policy.probabilities(cols.obs, cols.mask)[np.arange(n), cols.action]
    values = np.asarray(policy.value(cols.obs), dtype=np.float64)
    weight = np.minimum(cfg.reuse_weight_cap, pi_old / cols.behaviour_prob)
    if cfg.human_choice_anchor == "policy":
        weight = np.where(cols.human_chosen, 1.0, weight)
    weight = weight * u
    value_weight = (~cols.overridden).astype(np.float64) * u
    advantage = target - values + cols.human
    return _part(cols, advantage, pi_old, weight, target, value_weight)


def _part(
    cols: Columns, advantage: F64, anchor: F64, weight: F64, target: F64, value_weight: F64
) -> UpdateSamples:
    """One group of samples (fresh or re-used), before they are joined and cast."""
    mask_add = np.where(cols.mask, 0.0, _MASKED).astype(np.float32)
    return UpdateSamples(
        cols.obs, mask_add, cols.action, advantage, anchor, weight, target, value_weight
    )


def human_part(config: SPPOConfig, transitions: Sequence[Transition]) -> F64:
    """The human's reward terms of each transition, credited to it (0 under ``gae``)."""
    if config.human_credit != "immediate":
        return np.zeros(len(transitions))
    return np.array(
        [0.0 if t.task_reward is None else t.reward - t.task_reward for t in transitions],
        dtype=np.float64,
    )


def stack_obs(transitions: Sequence[Transition], name: str) -> F32:
    """The observations ``name`` (``obs`` or ``next_obs``) of ``transitions`` as ``(N, D)``."""
    if not transitions:
        return np.zeros((0, 0), dtype=np.float32)
    return np.array([getattr(t, name) for t in transitions], dtype=np.float32)


def check_behaviour(transitions: Sequence[Transition]) -> None:
    for t in transitions:
        mu = float(t.behaviour_prob)
        # NaN is left to the update's non-finite guard (rejected with a warning, and never
        # retained: SharedRolloutBuffer.commit); ±inf is outside (0, 1] like any other value.
        if not math.isnan(mu) and not 0.0 < mu <= 1.0 + 1e-9:
            raise ConfigError(
                f"transition (LH step {t.lh_step}, step {t.step}) has behaviour_prob = {mu}; "
                "it must be in (0, 1]: the probability the executed action had"
            )
        if not (0 <= int(t.action) < 4) or not bool(np.asarray(t.mask)[int(t.action)]):
            raise ConfigError(
                f"transition (LH step {t.lh_step}, step {t.step}) records action {t.action}, "
                "which its mask forbids"
            )
