"""Wall time and env steps to "solved" on the default layout: our PPO vs SB3 PPO vs MaskablePPO.

"Solved" = the greedy policy's mean task return over 100 episodes from the layout's start
reaches 95 % of the planner's optimal return; every learner is evaluated by the same
function (SB3 models through ``Policy.from_sb3``) after each of its rollouts, and the
evaluation time is excluded from every wall time. Same environment for all: the ``paper``
layout, random start cells, task reward R1, no simulated operators; SB3 ``PPO`` has no action
masking, so it trains through ``NoopOnInvalidAction`` (a masked move costs a step and 0.03),
MaskablePPO reads ``action_masks()``. SB3 runs with its default hyperparameters and
MlpPolicy (2 × 64 tanh, the same networks). Torch and BLAS use one thread for all.

A run that does not solve within its budget is reported at the budget, marked ``>``: its
wall time is a lower bound, and so is the speedup computed from it.

    python bench/pretrain_vs_sb3.py [--quick] [--json]
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import time
from typing import Any

import torch

from shared_autonomy.env import FellerBuncherEnv
from shared_autonomy.planner import optimal_return
from shared_autonomy.policy import Policy
from shared_autonomy.ppo import single_threaded_blas
from shared_autonomy.pretrain import (
    NoopOnInvalidAction,
    OperatorModelConfig,
    PretrainConfig,
    evaluate_greedy,
    pretrain,
)

SOLVED = 0.95


def run_ours(seed: int, budget: int, operators: bool) -> tuple[float, int, bool]:
    config = PretrainConfig(
        total_steps=budget,
        seed=seed,
        stop_at_target=True,
        operator=OperatorModelConfig(enabled=operators),
    )
    result = pretrain(config)
    if result.reached_target:
        return result.target_train_s, int(result.target_steps or 0), True
    return result.train_s, result.env_steps, False


def run_sb3(algo: str, seed: int, budget: int) -> tuple[float, int, bool]:
    from sb3_contrib import MaskablePPO
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.logger import Logger

    threshold = SOLVED * optimal_return("paper")

    class Solved(BaseCallback):
        """Evaluates the policy at each rollout's end. SB3 calls that before it trains on
        the rollout just collected, so the policy evaluated is the one trained on the steps
        before it, and the time it took is that until this rollout began: the solve is
        charged there (learn() itself goes on for this rollout's update and one more step,
        work the policy evaluated never had, which charged SB3 about a fifth too much)."""

        def __init__(self) -> None:
            super().__init__()
            self.eval_s = 0.0
            self.began = self.rollout_began = 0.0
            self.eval_before = 0.0
            self.steps_before = 0
            self.solved_at: int | None = None
            self.solved_s = math.nan

        def _on_training_start(self) -> None:
            self.began = time.perf_counter()

        def _on_rollout_start(self) -> None:
            self.rollout_began, self.eval_before = time.perf_counter(), self.eval_s
            self.steps_before = self.num_timesteps

        def _on_step(self) -> bool:
            return self.solved_at is None  # False ends learn() at the next step

        def _on_rollout_end(self) -> None:
            start = time.perf_counter()
            policy = Policy.from_sb3(self.model, layout="paper", encoder="paper")
            if self.solved_at is None and evaluate_greedy(policy, "paper", 100) >= threshold:
                self.solved_at = self.steps_before
                self.solved_s = self.rollout_began - self.began - self.eval_before
            self.eval_s += time.perf_counter() - start

    env: Any = FellerBuncherEnv(random_start=True)
    model: PPO | MaskablePPO
    if algo == "PPO":
        model = PPO("MlpPolicy", NoopOnInvalidAction(env), seed=seed, device="cpu", verbose=0)
    else:
        model = MaskablePPO("MlpPolicy", env, seed=seed, device="cpu", verbose=0)
    model.set_logger(Logger(None, []))  # SB3's own would leave an empty /tmp/SB3-<time> per run
    callback = Solved()
    start = time.perf_counter()
    model.learn(total_timesteps=budget, callback=callback)
    wall = time.perf_counter() - start - callback.eval_s
    if callback.solved_at is not None:
        return callback.solved_s, callback.solved_at, True
    return wall, int(model.num_timesteps), False


def fmt(seconds: float, solved: bool) -> str:
    return f"{'' if solved else '>'}{seconds:.1f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="1 seed, SB3 capped (< 1 min)")
    parser.add_argument("--json", action="store_true", help="print a JSON line at the end")
    args = parser.parse_args()
    torch.set_num_threads(1)
    seeds = [0] if args.quick else [0, 1, 2]
    sb3_budget = 12_288 if args.quick else 300_000
    ours_budget = 500_000
    rows: dict[str, list[tuple[float, int, bool]]] = {
        "ours": [],
        "ours + operators": [],
        "SB3 PPO": [],
        "MaskablePPO": [],
    }
    with single_threaded_blas():
        for seed in seeds:
            rows["ours"].append(run_ours(seed, ours_budget, operators=False))
            rows["ours + operators"].append(run_ours(seed, ours_budget, operators=True))
            rows["SB3 PPO"].append(run_sb3("PPO", seed, sb3_budget))
            rows["MaskablePPO"].append(run_sb3("MaskablePPO", seed, sb3_budget))
    medians = {name: statistics.median(r[0] for r in runs) for name, runs in rows.items()}
    steps = {name: statistics.median(r[1] for r in runs) for name, runs in rows.items()}
    all_solved = {name: all(r[2] for r in runs) for name, runs in rows.items()}
    print(
        f"Time to solved (greedy return >= {SOLVED:.0%} of optimal {optimal_return('paper'):.3f})"
        f" on 'paper', seeds {seeds}; budgets: ours {ours_budget}, SB3 {sb3_budget} env steps"
        + (" (--quick cap)" if args.quick else "")
    )
    print(
        f"{'learner':<18} {'wall s per seed':<26} {'median s':>9} {'median steps':>13} "
        f"{'vs ours':>8}"
    )
    for name, runs in rows.items():
        per_seed = ", ".join(fmt(r[0], r[2]) for r in runs)
        mark = "" if all_solved[name] else ">"
        ratio = medians[name] / medians["ours"]
        print(
            f"{name:<18} {per_seed:<26} {mark + f'{medians[name]:.1f}':>9} "
            f"{steps[name]:>13.0f} {ratio:>7.1f}x"
        )
    speedup = medians["SB3 PPO"] / medians["ours"]
    bound = "" if all_solved["SB3 PPO"] else " (lower bound: SB3 PPO hit its budget)"
    print(
        f"speedup vs SB3 PPO (median wall): {speedup:.1f}x{bound}; target >= 5x: "
        f"{'met' if speedup >= 5 else 'NOT met'}"
    )
    if args.json:
        print(
            json.dumps(
                {
                    "ours_wall_s": round(medians["ours"], 3),
                    "ours_with_operators_wall_s": round(medians["ours + operators"], 3),
                    "sb3_ppo_wall_s": round(medians["SB3 PPO"], 3),
                    "sb3_maskable_wall_s": round(medians["MaskablePPO"], 3),
                    "speedup_vs_sb3_ppo": round(speedup, 2),
                    "ours_steps": steps["ours"],
                    "sb3_ppo_steps": steps["SB3 PPO"],
                    "sb3_maskable_steps": steps["MaskablePPO"],
                    "sb3_ppo_all_solved": all_solved["SB3 PPO"],
                    "sb3_maskable_all_solved": all_solved["MaskablePPO"],
                    "seeds": len(seeds),
                }
            )
        )


if __name__ == "__main__":
    main()
