"""How a pre-trained policy is judged: its greedy return, its agreement with the planner, and the
record of a training run."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode

from shared_autonomy.env import FellerBuncherVectorEnv
from shared_autonomy.env.layout import load_layout
from shared_autonomy.env.world import WorldTables
from shared_autonomy.policy import Policy
from shared_autonomy.pretrain.config import PretrainConfig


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
