"""The shared PPO's update loop (paper Algorithm 1, lines 16–27): advantages, epochs until the
KL or the loss says stop, backtracking, and the rejection of a non-finite update."""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import asdict
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shared_autonomy.buffer import SharedRolloutBuffer
from shared_autonomy.errors import ConfigError
from shared_autonomy.policy import Policy
from shared_autonomy.ppo import gae, single_threaded_blas
from shared_autonomy.sppo.config import SPPOConfig, UpdateRejectedWarning, UpdateStats
from shared_autonomy.sppo.engine import Engine, LossTerms
from shared_autonomy.sppo.samples import Columns, UpdateSamples, columns, stack_obs, update_samples
from shared_autonomy.transitions import Transition

F32 = NDArray[np.float32]
F64 = NDArray[np.float64]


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

    def advantages(
        self, policy: Policy, episode: Sequence[Transition], cols: Columns | None = None
    ) -> tuple[F64, F64]:
        """Advantages and the critic's λ-return targets of one episode under ``policy``'s
        ``V_φ`` (see :attr:`SPPOConfig.human_credit`); ``cols``: the episode's
        :class:`Columns`, if already built."""
        cfg = self.config
        if cols is None:
            cols = columns(cfg, episode)
        values = np.asarray(policy.value(cols.obs), dtype=np.float64)
        next_values = np.asarray(policy.value(stack_obs(episode, "next_obs")), dtype=np.float64)
        if cfg.human_credit == "immediate":
            rewards = np.array(
                [t.reward if t.task_reward is None else t.task_reward for t in episode],
                dtype=np.float64,
            )
        else:
            rewards = np.array([t.reward for t in episode], dtype=np.float64)
        terminated = np.array([t.terminated for t in episode], dtype=bool)
        truncated = np.array([t.truncated for t in episode], dtype=bool)
        advantages, targets = gae(
            rewards,
            values,
            next_values,
            terminated,
            truncated,
            cfg.gamma,
            cfg.gae_lambda,
            cols.overridden,
        )
        return advantages + cols.human, targets

    def update(
        self,
        policy: Policy,
        buffer: SharedRolloutBuffer,
        episode_transitions: Sequence[Transition] | None = None,
    ) -> UpdateStats:
        """One long-horizon step: train ``policy`` in place on the episode and the buffer.

        ``episode_transitions`` defaults to the buffer's current episode. Afterwards the
        buffer retains the episode's samples that carry a human signal (see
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
        fresh = columns(self.config, episode)
        retained = list(buffer.retained)
        reused = columns(self.config, [r.transition for r in retained])
        self.updates += 1
        if not episode and not retained:
            buffer.commit(np.zeros(0), episode)
            return _stats(True, "no_samples", 0, 0, 0, 0, None, 0.0, 0.0, start)
        with single_threaded_blas():
            if episode:
                advantages, targets = self.advantages(policy, episode, fresh)
            else:
                advantages = targets = np.zeros(0)
            stored = np.array([r.target for r in retained], dtype=np.float64)
            batch = update_samples(
                self.config, policy, fresh, advantages, targets, reused,
                buffer.priority_weights(), retained_targets=stored,
            )  # fmt: skip
            stats = self._train(policy, batch, len(episode), len(retained), start)
        buffer.commit(targets, episode)
        return stats

    def _train(
        self, policy: Policy, batch: UpdateSamples, n_fresh: int, n_reused: int, start: float
    ) -> UpdateStats:
        cfg = self.config
        n = batch.size
        engine = Engine(policy, cfg)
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
        engine: Engine,
        batch: UpdateSamples,
        theta_before: F32,
        p_old: F64,
        logp_old: F32,
    ) -> tuple[LossTerms, float]:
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
    terms: LossTerms | None,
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
