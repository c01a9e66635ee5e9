"""The PPO loop of pre-training: rollouts of the batched world with the operator model in the loop,
GAE, clipped-surrogate minibatch steps, greedy evaluations (see :mod:`shared_autonomy.pretrain`)."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from gymnasium.vector import AutoresetMode
from numpy.typing import NDArray

from shared_autonomy.env import FellerBuncherVectorEnv
from shared_autonomy.env.actions import N_ACTIONS
from shared_autonomy.env.geometry import deviations
from shared_autonomy.errors import ConfigError
from shared_autonomy.planner import optimal_return
from shared_autonomy.policy import Policy
from shared_autonomy.ppo import gae, single_threaded_blas
from shared_autonomy.pretrain.config import PretrainConfig
from shared_autonomy.pretrain.evaluation import Evaluation, PretrainResult, evaluate_greedy
from shared_autonomy.pretrain.operators import VectorOperatorModel

IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]
FloatArray = NDArray[np.float64]


def _sample(probs: FloatArray, rng: np.random.Generator) -> IntArray:
    cumulative = np.cumsum(probs, axis=1)
    u = rng.random(probs.shape[0]) * cumulative[:, -1]
    # The first index whose cumulative mass exceeds u: never a zero-probability action.
    chosen: IntArray = np.minimum((cumulative <= u[:, None]).sum(axis=1), N_ACTIONS - 1)
    return chosen.astype(np.int64)


def pretrain(
    config: PretrainConfig | None = None,
    progress: Callable[[int, Evaluation | None], None] | None = None,
) -> PretrainResult:
    """Train π0 by PPO; ``progress(env_steps, last_evaluation)`` is called after each update."""
    config = config if config is not None else PretrainConfig()
    threads = torch.get_num_threads()
    torch.set_num_threads(config.torch_threads)
    try:
        with single_threaded_blas():
            return _Trainer(config).run(progress)
    finally:
        torch.set_num_threads(threads)


class _Trainer:
    def __init__(self, config: PretrainConfig) -> None:
        self.config = config
        self.env = FellerBuncherVectorEnv(
            num_envs=config.num_envs,
            layout=config.layout,
            encoder=config.encoder,
            random_start=config.random_start,
            autoreset_mode=AutoresetMode.SAME_STEP,
        )
        self.tables = self.env.tables
        obs_dim = self.env.encoder.size(self.tables)
        self.policy = Policy(
            obs_dim,
            config.policy,
            encoder_name=config.encoder,
            layout_name=self.tables.layout.name,
            seed=config.seed,
        )
        self.optimiser = torch.optim.Adam(
            self.policy.net.parameters(), lr=config.learning_rate, eps=config.adam_eps
        )
        self.rng = np.random.default_rng(config.seed)
        self.operators = VectorOperatorModel(
            self.tables, config.num_envs, config.operator, np.random.default_rng(config.seed + 1)
        )
        self.optimum = optimal_return(self.tables.layout)
        if not self.optimum > 0:  # progress is read as a share of it
            raise ConfigError(
                f"layout {self.tables.layout.name!r}: the planner's optimal return is "
                f"{self.optimum:.3f}, and pre-training measures progress as a share of it, "
                "which needs it positive: give the layout a grab_bonus or unload_bonus that "
                "outweighs its time_cost over an episode"
            )

    def run(self, progress: Callable[[int, Evaluation | None], None] | None) -> PretrainResult:
        cfg = self.config
        start = time.perf_counter()
        eval_time = 0.0
        history: list[Evaluation] = []
        obs, info = self.env.reset(seed=cfg.seed)
        plan_start = np.ones(cfg.num_envs, dtype=bool)
        steps = updates = 0
        reached: Evaluation | None = None
        reached_train_s = math.nan
        best: tuple[float, Policy] | None = None
        last: Evaluation | None = None
        batch_steps = cfg.num_envs * cfg.rollout_steps
        while steps + batch_steps <= cfg.total_steps:  # at least once: total >= one batch
            rollout, obs, info, plan_start = self._rollout(obs, info, plan_start)
            steps += batch_steps
            self._update(rollout)
            updates += 1
            if updates % cfg.eval_every == 0 or steps + batch_steps > cfg.total_steps:
                t0 = time.perf_counter()
                mean = evaluate_greedy(self.policy, cfg.layout, cfg.eval_episodes)
                eval_time += time.perf_counter() - t0
                last = Evaluation(steps, mean, mean / self.optimum)
                history.append(last)
                if reached is None and last.fraction >= cfg.target_fraction:
                    reached = last
                    reached_train_s = time.perf_counter() - start - eval_time
                if cfg.keep_best and (best is None or last.fraction >= best[0]):
                    best = (last.fraction, self.policy.copy())
            if progress is not None:
                progress(steps, last)
            if reached is not None and (cfg.stop_at_target or cfg.degrade is not None):
                break
        wall = time.perf_counter() - start
        policy = self.policy
        if cfg.degrade is None and best is not None and best[0] > history[-1].fraction:
            policy = best[1]
        final = evaluate_greedy(policy, cfg.layout, cfg.eval_episodes) if history else math.nan
        return PretrainResult(
            policy=policy,
            config=cfg,
            env_steps=steps,
            train_s=wall - eval_time,
            wall_s=wall,
            optimal_return=self.optimum,
            final_return=final,
            reached_target=reached is not None,
            target_steps=reached.env_steps if reached is not None else None,
            target_train_s=reached_train_s,
            solved=bool(final >= cfg.solved_fraction * self.optimum),
            history=history,
        )

    def _rollout(
        self, obs: NDArray[np.float32], info: dict[str, Any], plan_start: BoolArray
    ) -> tuple[Rollout, NDArray[np.float32], dict[str, Any], BoolArray]:
        cfg, env, policy = self.config, self.env, self.policy
        rollout = Rollout.empty(cfg.rollout_steps, cfg.num_envs, obs.shape[1])
        rows = np.arange(cfg.num_envs)
        for k in range(cfg.rollout_steps):
            mask = info["action_mask"]
            fresh = np.zeros(cfg.num_envs, dtype=bool)
            if cfg.operator.enabled:
                human, fresh = self.operators.act(env.state, plan_start)
                if fresh.any():
                    env.set_human_actions(np.where(fresh, human, env.state.human_action))
                    obs = env.observe()
            probs = policy.probabilities(obs, mask)
            action = _sample(probs, self.rng)
            rollout.obs[k], rollout.mask[k], rollout.action[k] = obs, mask, action
            rollout.logp[k] = np.log(probs[rows, action])
            rollout.value[k] = policy.value(obs)
            human_now = env.state.human_action.copy()
            obs, reward, terminated, truncated, info = env.step(action)
            reward = reward.astype(np.float64)
            if fresh.any():
                r2 = -deviations(action, human_now)
                reward = reward + cfg.operator.r2_weight * np.where(fresh, r2, 0.0)
            rollout.reward[k] = reward
            rollout.terminated[k], rollout.truncated[k] = terminated, truncated
            if truncated.any():  # bootstrap the cut-off episodes from their last state
                rollout.final_value[k, truncated] = policy.value(info["final_obs"][truncated])
            plan_start = terminated | truncated | (info["unloaded"] > 0)
        rollout.last_value[:] = policy.value(obs)
        return rollout, obs, info, plan_start

    def _update(self, rollout: Rollout) -> None:
        cfg = self.config
        advantages, returns = gae(
            rollout.reward,
            rollout.value,
            rollout.next_values(),
            rollout.terminated,
            rollout.truncated,
            cfg.gamma,
            cfg.gae_lambda,
        )
        obs = torch.from_numpy(rollout.obs.reshape(-1, rollout.obs.shape[-1]))
        mask = torch.from_numpy(rollout.mask.reshape(-1, N_ACTIONS))
        action = torch.from_numpy(rollout.action.reshape(-1))
        logp_old = torch.from_numpy(rollout.logp.reshape(-1)).float()
        adv = torch.from_numpy(advantages.reshape(-1)).float()
        ret = torch.from_numpy(returns.reshape(-1)).float()
        total = obs.shape[0]
        size = total // cfg.minibatches
        for _ in range(cfg.epochs):
            order = torch.from_numpy(self.rng.permutation(total))
            for lo in range(0, size * cfg.minibatches, size):
                idx = order[lo : lo + size]
                self._minibatch_step(
                    obs[idx], mask[idx], action[idx], logp_old[idx], adv[idx], ret[idx]
                )
        self.policy.refresh()

    def _minibatch_step(
        self,
        obs: torch.Tensor,
        mask: torch.Tensor,
        action: torch.Tensor,
        logp_old: torch.Tensor,
        a: torch.Tensor,
        ret: torch.Tensor,
    ) -> None:
        """One clipped-surrogate Adam step on a minibatch (cleanrl's PPO loss)."""
        cfg = self.config
        logp_all = self.policy.torch_log_probs(obs, mask)
        logp = logp_all.gather(1, action[:, None]).squeeze(1)
        ratio = torch.exp(logp - logp_old)
        a = (a - a.mean()) / (a.std() + 1e-8)
        surrogate = torch.min(ratio * a, ratio.clamp(1 - cfg.clip_range, 1 + cfg.clip_range) * a)
        p = logp_all.exp()
        entropy = -(p * logp_all.masked_fill(~mask, 0.0)).sum(1)
        value = self.policy.torch_values(obs)
        loss = (
            -surrogate.mean()
            + cfg.value_coef * ((value - ret) ** 2).mean()
            - cfg.entropy_coef * entropy.mean()
        )
        self.optimiser.zero_grad(set_to_none=True)
        loss.backward()  # type: ignore[no-untyped-call]
        torch.nn.utils.clip_grad_norm_(list(self.policy.net.parameters()), cfg.max_grad_norm)
        self.optimiser.step()


@dataclass
class Rollout:
    """One batch of pre-training experience: ``(T, N)`` arrays, T steps of N copies."""

    obs: NDArray[np.float32]
    """``(T, N, D)`` encoded states the policy acted on."""
    mask: BoolArray
    """``(T, N, 4)`` permissible actions."""
    action: IntArray
    logp: FloatArray
    """``log π_old(a | s)`` of the sampled actions."""
    value: FloatArray
    """``V(s)`` before each step."""
    reward: FloatArray
    """Task reward, plus the operators' weighted R2 where they gave a direct action."""
    terminated: BoolArray
    truncated: BoolArray
    final_value: FloatArray
    """``V`` of the final state of a copy truncated at that step (autoreset replaced it)."""
    last_value: FloatArray
    """``(N,)`` ``V`` of the states after the last step, to bootstrap from."""

    @classmethod
    def empty(cls, steps: int, copies: int, obs_dim: int) -> Rollout:
        shape = (steps, copies)
        return cls(
            obs=np.zeros((*shape, obs_dim), dtype=np.float32),
            mask=np.zeros((*shape, N_ACTIONS), dtype=bool),
            action=np.zeros(shape, dtype=np.int64),
            logp=np.zeros(shape),
            value=np.zeros(shape),
            reward=np.zeros(shape),
            terminated=np.zeros(shape, dtype=bool),
            truncated=np.zeros(shape, dtype=bool),
            final_value=np.zeros(shape),
            last_value=np.zeros(copies),
        )

    def next_values(self) -> FloatArray:
        """``V(s'_t)`` of every step: the next step's value, the bootstrap after the last step,
        and the final state's value where a copy was truncated (and then reset)."""
        following = np.concatenate([self.value[1:], self.last_value[None]], axis=0)
        next_values: FloatArray = np.where(self.truncated, self.final_value, following)
        return next_values
