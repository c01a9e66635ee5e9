"""The settings of pre-training: the operator model in the loop and the training run."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from shared_autonomy.errors import ConfigError
from shared_autonomy.policy import PolicyConfig
from shared_autonomy.ppo import PPOConfig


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
        seed = self.seed
        if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**63:
            raise ConfigError(
                f"PretrainConfig.seed = {seed!r} must be an integer in 0..2**63 - 1 (--seed)"
            )
        batch = self.num_envs * self.rollout_steps
        if self.total_steps < batch:  # the loop spends whole batches: a smaller one overran it
            raise ConfigError(
                f"PretrainConfig.total_steps = {self.total_steps} is less than one batch: the "
                f"budget is spent a batch of num_envs × rollout_steps = {batch} steps at a time; "
                f"give at least {batch}"
            )
        if batch < 2 * self.minibatches:
            raise ConfigError(
                f"PretrainConfig: batch num_envs × rollout_steps = "
                f"{batch} is smaller than 2 × minibatches = "
                f"{2 * self.minibatches}: each minibatch needs at least 2 samples (its "
                "advantages are normalised by their spread); raise --num-envs or --rollout-steps"
            )
        if not 0 < self.solved_fraction <= 1:
            raise ConfigError(
                f"PretrainConfig.solved_fraction = {self.solved_fraction} must be in (0, 1]"
            )
        if self.degrade is not None and not 0 < self.degrade < self.solved_fraction:
            raise ConfigError(
                f"PretrainConfig.degrade = {self.degrade} must be in (0, {self.solved_fraction}) "
                "(below solved_fraction): the share of the optimal return to stop at"
            )

    @property
    def target_fraction(self) -> float:
        return self.degrade if self.degrade is not None else self.solved_fraction
