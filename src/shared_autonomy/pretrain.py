"""Pre-training of the base policy π0 by PPO on the batched cell world (paper §3.2, §7.1).

The same actor-critic the study fine-tunes (:class:`~shared_autonomy.policy.Policy`) is
trained by a plain PPO loop in torch on :class:`~shared_autonomy.env.FellerBuncherVectorEnv`
(all copies stepped in one numpy operation, random start cells for coverage), with a
vectorised model of operators in the loop so that π0 learns to read the human-action part
of its observation.

Operator model (pre-training only; the study's per-participant operators live in
:mod:`shared_autonomy.operators`)
    Each copy has a hidden target goal. At the start of every plan (episode start, and after
    each unload) the target is drawn uniformly from the goal space G; when the target leaves
    G (its object was grabbed, or the end-effector filled up) it is redrawn from G at once
    (with capacity 1: the storage). At a plan start the operator gives, with probability
    ``plan_start_prob``, a direct action toward its target (uniform among the actions that
    shorten the step distance), and at any other step with probability ``step_prob``. The
    action is written into the observation (``set_human_actions``) before the autonomy
    acts, and at those steps the reward adds the paper's ``c2 · R2`` (Eq. 4), with
    ``R2 = −|e|``, ``e`` the normalised deviation of the autonomy's action from the
    human's: 0 same, 0.5 perpendicular, 1 opposite.

"Solved"
    The greedy policy (``argmax π0``, no human input) from the layout's start reaches, as
    the mean task return R1 over ``eval_episodes`` = 100 evaluation episodes, 95 % of the
    planner's optimal return (:func:`shared_autonomy.planner.optimal_return`).

Sub-optimal variant (``degrade``)
    The paper fine-tunes "a pre-trained, intentionally sub-optimal model" (§7.1). With
    ``degrade = f`` training stops at the first evaluation whose greedy return reaches
    ``f`` × optimal, instead of using the whole budget. The greedy return from the start
    jumps (a deterministic policy either loops or completes the task), so that first
    policy may already finish well from the start; what the early stop leaves sub-optimal
    is the rest: soft probabilities, and optimal actions in fewer task states off the
    nominal path (:func:`optimal_agreement`; 55 % vs 73 % for the shipped pair), which the
    long-horizon updates can improve. Same seed → the same run up to that point.

>>> config = PretrainConfig(total_steps=2048, num_envs=16, rollout_steps=32, seed=0)
>>> result = pretrain(config)
>>> result.env_steps, result.policy.encoder_name, result.optimal_return > 3.5
(2048, 'paper', True)
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector import AutoresetMode
from numpy.typing import NDArray

from shared_autonomy.env import FellerBuncherEnv, FellerBuncherVectorEnv
from shared_autonomy.env.actions import N_ACTIONS
from shared_autonomy.env.geometry import deviations
from shared_autonomy.env.layout import load_layout
from shared_autonomy.env.world import NO_HUMAN_ACTION, WorldState, WorldTables, goal_membership
from shared_autonomy.errors import ConfigError
from shared_autonomy.planner import actions_toward, optimal_return
from shared_autonomy.policy import Policy, PolicyConfig
from shared_autonomy.ppo import PPOConfig, gae
from shared_autonomy.sppo import single_threaded_blas

IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]
FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class OperatorModelConfig:
    """The vectorised operators of pre-training (see the module docstring)."""

    enabled: bool = True
    """Put operators in the loop at all."""
    plan_start_prob: float = 0.5
    """Probability of a direct action at the start of a plan (episode start, after unload)."""
    step_prob: float = 0.05
    """Probability of a direct action at any other step."""
    r2_weight: float = 4.0
    """``c2`` of Eq. 4 (paper §7.2: c = [1, 4, 8, 16])."""

    def __post_init__(self) -> None:
        for name in ("plan_start_prob", "step_prob"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ConfigError(f"OperatorModelConfig.{name} = {value} must be in [0, 1]")
        if not (math.isfinite(self.r2_weight) and self.r2_weight >= 0):
            raise ConfigError(f"OperatorModelConfig.r2_weight = {self.r2_weight} must be >= 0")


@dataclass(frozen=True)
class PretrainConfig(PPOConfig):
    """Settings of PPO pre-training: the PPO hyper-parameters
    (:class:`~shared_autonomy.ppo.PPOConfig`, shared with the long-horizon update) and the
    training loop's own."""

    layout: str = "paper"
    """Shipped layout name or layout file."""
    encoder: str = "paper"
    """Observation encoder the policy reads."""
    total_steps: int = 1_000_000
    """Budget of environment steps (all copies together)."""
    num_envs: int = 64
    """Copies stepped together."""
    rollout_steps: int = 32
    """Steps per copy between updates (batch = num_envs × rollout_steps)."""
    epochs: int = 4
    """Passes over each batch."""
    minibatches: int = 4
    """Minibatches per pass."""
    random_start: bool = True
    """Start training episodes in random free cells (coverage of off-plan states)."""
    operator: OperatorModelConfig = field(default_factory=OperatorModelConfig)
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    solved_fraction: float = 0.95
    """Share of the optimal return that counts as solved."""
    degrade: float | None = None
    """Sub-optimal π0: stop at the first evaluation reaching this share of the optimal
    return (None: train the whole budget)."""
    stop_at_target: bool = False
    """Without ``degrade``: stop at the first solved evaluation instead of using the whole
    budget (what the benchmark times)."""
    keep_best: bool = True
    """Without ``degrade``: return the best-evaluated policy (the latest among equals)
    rather than the last one, since PPO's greedy return can dip late in training."""
    eval_episodes: int = 100
    """Greedy evaluation episodes from the layout's start."""
    eval_every: int = 1
    """Evaluate after every this many updates."""
    seed: int = 0
    torch_threads: int = 1
    """Torch intra-op threads during training (restored afterwards)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        positive = ("total_steps", "num_envs", "rollout_steps", "epochs", "minibatches")
        for name in (*positive, "eval_episodes", "eval_every", "torch_threads"):
            if int(getattr(self, name)) < 1:
                raise ConfigError(f"PretrainConfig.{name} = {getattr(self, name)} must be >= 1")
        if self.num_envs * self.rollout_steps < self.minibatches:
            raise ConfigError(
                f"PretrainConfig: batch num_envs × rollout_steps = "
                f"{self.num_envs * self.rollout_steps} is smaller than minibatches = "
                f"{self.minibatches}"
            )
        if not 0 < self.solved_fraction <= 1:
            raise ConfigError(
                f"PretrainConfig.solved_fraction = {self.solved_fraction} must be in (0, 1]"
            )
        if self.degrade is not None and not 0 < self.degrade < self.solved_fraction:
            raise ConfigError(
                f"PretrainConfig.degrade = {self.degrade} must be in (0, solved_fraction = "
                f"{self.solved_fraction}): the share of the optimal return to stop at"
            )

    @property
    def target_fraction(self) -> float:
        return self.degrade if self.degrade is not None else self.solved_fraction


class VectorOperatorModel:
    """Hidden-goal operators for N copies of the world (see the module docstring)."""

    def __init__(
        self, tables: WorldTables, n: int, config: OperatorModelConfig, rng: np.random.Generator
    ) -> None:
        self.tables = tables
        self.config = config
        self.rng = rng
        self.target = np.zeros(n, dtype=np.int64)
        """Goal candidate index (objects ``0..K-1``, storage ``K``) of each copy."""
        self._rows = np.arange(n)

    def _draw(self, state: WorldState, rows: BoolArray) -> None:
        members = goal_membership(self.tables, state)[rows]
        scores = np.where(members, self.rng.random(members.shape), -1.0)
        self.target[rows] = scores.argmax(axis=1)

    def act(self, state: WorldState, plan_start: BoolArray) -> tuple[IntArray, BoolArray]:
        """Human actions for this step (−1: none) and which copies gave one now."""
        n = self.target.shape[0]
        if plan_start.any():
            self._draw(state, plan_start)
        members = goal_membership(self.tables, state)
        lost = ~members[self._rows, self.target] & members.any(axis=1)
        if lost.any():
            self._draw(state, lost)
        prob = np.where(plan_start, self.config.plan_start_prob, self.config.step_prob)
        fresh = self.rng.random(n) < prob
        goal_cell = self.tables.goal_cells[self.target]
        toward = actions_toward(self.tables, state.cell, goal_cell)
        fresh &= toward.any(axis=1)
        scores = np.where(toward, self.rng.random((n, N_ACTIONS)), -1.0)
        actions = np.where(fresh, scores.argmax(axis=1), NO_HUMAN_ACTION)
        return actions, fresh


@dataclass(frozen=True)
class Evaluation:
    env_steps: int
    mean_return: float
    fraction: float
    """``mean_return / optimal_return``."""


@dataclass
class PretrainResult:
    """What :func:`pretrain` produced."""

    policy: Policy
    config: PretrainConfig
    env_steps: int
    train_s: float
    """Wall time of training, evaluations excluded."""
    wall_s: float
    """Wall time including evaluations."""
    optimal_return: float
    final_return: float
    """Greedy mean return at the end."""
    reached_target: bool
    """The target share (solved, or ``degrade``) was reached."""
    target_steps: int | None
    """Environment steps at the first evaluation that reached the target."""
    target_train_s: float
    """Training wall time (evaluations excluded) until then; NaN if never reached."""
    solved: bool
    """The final policy is solved (≥ ``solved_fraction`` of the optimal return)."""
    history: list[Evaluation] = field(default_factory=list)

    def metadata(self) -> dict[str, Any]:
        """JSON-like summary stored in the checkpoint."""
        config = asdict(self.config)
        return {
            "trainer": "shared_autonomy.pretrain",
            "config": _jsonable(config),
            "env_steps": self.env_steps,
            "train_s": round(self.train_s, 3),
            "optimal_return": self.optimal_return,
            "final_return": self.final_return,
            "final_fraction": self.final_return / self.optimal_return,
            "solved": self.solved,
            "reached_target": self.reached_target,
            "target_steps": self.target_steps,
        }


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    return value


def evaluate_greedy(policy: Policy, layout: str = "paper", episodes: int = 100) -> float:
    """Mean task return R1 of ``argmax π0`` over ``episodes`` episodes from the layout's
    start, without human input (all copies run in one vector env)."""
    env = FellerBuncherVectorEnv(
        num_envs=episodes,
        layout=layout,
        encoder=policy.encoder_name,
        autoreset_mode=AutoresetMode.SAME_STEP,
    )
    obs, info = env.reset(seed=0)
    returns = np.zeros(episodes)
    running = np.ones(episodes, dtype=bool)
    while running.any():
        probs = policy.probabilities(obs, info["action_mask"])
        obs, reward, terminated, truncated, info = env.step(probs.argmax(axis=1))
        returns += np.where(running, reward, 0.0)
        running &= ~(terminated | truncated)
    return float(returns.mean())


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
        while steps == 0 or steps + batch_steps <= cfg.total_steps:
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


class NoopOnInvalidAction(gym.Wrapper[Any, Any, Any, Any]):
    """For learners without action masking (Stable-Baselines3 ``PPO``): an impermissible
    action leaves the world where it is, costs ``penalty`` and counts as a step of the
    episode's limit, instead of raising. MaskablePPO and our trainer never need it.

    >>> env = NoopOnInvalidAction(FellerBuncherEnv())
    >>> _ = env.reset(seed=0)
    >>> _, reward, _, _, info = env.step(3)     # B at ring 0 leaves the band
    >>> reward, info["invalid_action"], info["cell"]
    (-0.03, True, (0, 0))
    """

    def __init__(self, env: gym.Env[Any, Any], penalty: float = 0.03) -> None:
        super().__init__(env)
        self.penalty = float(penalty)
        self._last_obs: Any = None
        self._last_info: dict[str, Any] = {}

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self._last_obs, self._last_info = obs, info
        return obs, info

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        inner: FellerBuncherEnv = self.env.unwrapped  # type: ignore[assignment]
        if not bool(inner.action_masks()[int(action)]):
            inner.state.steps += 1
            truncated = int(inner.state.steps[0]) >= inner.max_steps
            info = {**self._last_info, "invalid_action": True, "step": int(inner.state.steps[0])}
            return self._last_obs, -self.penalty, False, truncated, info
        obs, reward, terminated, truncated, info = self.env.step(action)
        info["invalid_action"] = False
        self._last_obs, self._last_info = obs, info
        return obs, reward, terminated, truncated, info


def optimal_agreement(policy: Policy, layout: str = "paper") -> float:
    """Share of the layout's task states (every cell × load × objects standing, no human
    input) where ``argmax π0`` is an optimal action of the planner."""
    from shared_autonomy.env.encoding import get_encoder
    from shared_autonomy.planner import optimal_actions, task_states

    tables = WorldTables.of(load_layout(layout))
    state = task_states(tables.layout)
    obs = get_encoder(policy.encoder_name).encode(tables, state)
    probs = policy.probabilities(obs, tables.masks[state.cell])
    best = optimal_actions(tables.layout)
    return float(best[np.arange(best.shape[0]), probs.argmax(axis=1)].mean())
