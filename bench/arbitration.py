"""Arbitration side by side (issue 14): the paper's EXP-5 channels under each arbitration.

For study seeds 0, 1, 2 (``--quick``: seed 0 and 5 episodes) it runs one simulated study whose
experiments differ only in arbitration — ``EXP-5`` (the paper's policy adapting), ``EXP-5:blend``,
``EXP-5:hindsight``, ``EXP-5:copilot``, ``EXP-5:route``, ``EXP-5:adapting-marginal`` and
``EXP-5:none`` (π0 alone) — with the default population (10 people, the calibrated one) and the
default episodes, then prints per method the means over participants (and over the seeds) of
satisfaction, override rate, task return and episode length at LH step 1 and at the last LH step,
and the per-decision cost: p99 of ``Session.decide`` in µs at the §7.1 moment (a short-horizon step
open at ``[0, 0]`` after a direct action L), measured side by side in one process, with its ratio to
the paper's method.

Targets (issue 14): every arbitration's decision p99 ≤ 2× the paper's; beyond the paper, the best
method ≥ 0.90 satisfaction and ≤ 0.005 override rate at LH step 1. The benchmark reports whichever
wins; nothing is tuned to it.

``--json`` prints one object on the last line: ``{"seeds", "methods": {NAME: {"satisfaction_lh1",
"overrides_lh1", "task_return_lh1", "episode_length_lh1", "satisfaction_last", "overrides_last",
"decision_p99_us"}}, "best", "targets"}`` (means over the seeds), NAME one of ``adapting``,
``blend``, ``hindsight``, ``copilot``, ``route``, ``adapting-marginal``, ``none``.

    python bench/arbitration.py [--quick] [--json] [--workers N]
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from shared_autonomy.analysis import load_study
from shared_autonomy.channels import get_experiment
from shared_autonomy.env import Action, FellerBuncherEnv
from shared_autonomy.operators import ScriptedOperator
from shared_autonomy.policy import load_base_policy
from shared_autonomy.session import Session
from shared_autonomy.study import StudyConfig, run_study

SEEDS = (0, 1, 2)
METHODS = {
    "adapting": "EXP-5",
    "blend": "EXP-5:blend",
    "hindsight": "EXP-5:hindsight",
    "copilot": "EXP-5:copilot",
    "adapting-marginal": "EXP-5:adapting-marginal",
    "route": "EXP-5:route",
    "none": "EXP-5:none",
}
"""Method name → the experiment that runs EXP-5's channels with it."""
FIGURES = {
    "satisfaction": "satisfaction",
    "overrides": "override_rate",
    "task_return": "task_return",
    "episode_length": "episode_length",
}
"""Name in the JSON → column of the episode table."""
COST_RATIO_TARGET = 2.0
BEYOND = {"satisfaction_lh1": 0.90, "overrides_lh1": 0.005}


def study_means(
    seed: int, episodes: int, workers: int, folder: Path
) -> dict[str, dict[str, float]]:
    """Per method: the mean over participants of each figure at LH step 1 and the last."""
    db = folder / f"arbitration-seed{seed}.sqlite"
    config = StudyConfig(seed=seed, experiments=tuple(METHODS.values()), episodes=episodes)
    run_study(config, db, workers=workers)
    frame = load_study(str(db)).episodes
    last = int(frame["lh_step"].max())
    out: dict[str, dict[str, float]] = {}
    for method, experiment in METHODS.items():
        rows = frame[frame["experiment"] == experiment]
        figures: dict[str, float] = {}
        for name, column in FIGURES.items():
            for step, tag in ((1, "lh1"), (last, "last")):
                figures[f"{name}_{tag}"] = float(rows[rows["lh_step"] == step][column].mean())
        out[method] = figures
    return out


def decision_p99_us(n: int) -> dict[str, float]:
    """p99 of one ``Session.decide`` per method, at the §7.1 moment, interleaved in rounds."""
    policy = load_base_policy("paper")
    sessions = {}
    for method, experiment in METHODS.items():
        env = FellerBuncherEnv(encoder=policy.encoder_name)
        session = Session(env, policy, ScriptedOperator(), get_experiment(experiment))
        session.reset(seed=0)
        session._human_acted(int(Action.L))
        sessions[method] = session
    samples: dict[str, list[float]] = {m: [] for m in METHODS}
    for _ in range(n // 100):
        for method, session in sessions.items():
            for _ in range(100):
                start = time.perf_counter()
                session.decide()
                samples[method].append(time.perf_counter() - start)
    return {m: float(np.percentile(np.array(s) * 1e6, 99)) for m, s in samples.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="seed 0, 5 episodes")
    parser.add_argument("--json", action="store_true", help="print one JSON object last")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    seeds = SEEDS[:1] if args.quick else SEEDS
    episodes = 5 if args.quick else 10
    per_seed = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in seeds:
            per_seed.append(study_means(seed, episodes, args.workers, Path(tmp)))
    cost = decision_p99_us(2_000 if args.quick else 20_000)
    methods: dict[str, dict[str, float]] = {}
    for method in METHODS:
        keys = per_seed[0][method]
        methods[method] = {k: statistics.fmean(s[method][k] for s in per_seed) for k in keys}
        methods[method]["decision_p99_us"] = cost[method]
    best = max(
        methods, key=lambda m: (methods[m]["satisfaction_lh1"], -methods[m]["overrides_lh1"])
    )
    targets = targets_of(methods, best)
    print_table(methods, seeds, best, targets)
    if args.json:
        print(
            json.dumps({"seeds": list(seeds), "methods": methods, "best": best, "targets": targets})
        )


def targets_of(methods: dict[str, dict[str, float]], best: str) -> dict[str, Any]:
    paper = methods["adapting"]["decision_p99_us"]
    ratios = {m: v["decision_p99_us"] / paper for m, v in methods.items()}
    return {
        "decision_cost_ratio": {
            "target": COST_RATIO_TARGET,
            "value": ratios,
            "met": all(r <= COST_RATIO_TARGET for r in ratios.values()),
        },
        "beyond_the_paper": {
            "target": BEYOND,
            "value": {k: methods[best][k] for k in BEYOND},
            "met": methods[best]["satisfaction_lh1"] >= BEYOND["satisfaction_lh1"]
            and methods[best]["overrides_lh1"] <= BEYOND["overrides_lh1"],
        },
    }


def print_table(
    methods: dict[str, dict[str, float]], seeds: tuple[int, ...], best: str, targets: dict[str, Any]
) -> None:
    columns = (
        "satisfaction_lh1", "overrides_lh1", "task_return_lh1", "episode_length_lh1",
        "satisfaction_last", "overrides_last", "decision_p99_us",
    )  # fmt: skip
    print(f"EXP-5's channels under each arbitration, study seeds {list(seeds)} (means)")
    print(f"{'method':<19}" + "".join(f"{c:>20}" for c in columns) + f"{'cost ×':>9}")
    paper = methods["adapting"]["decision_p99_us"]
    for method, values in methods.items():
        cells = "".join(f"{values[c]:>20.3f}" for c in columns)
        print(f"{method:<19}{cells}{values['decision_p99_us'] / paper:>9.2f}")
    print(f"best at LH step 1: {best}")
    for name, target in targets.items():
        print(f"  {'met    ' if target['met'] else 'NOT met'}  {name}: {target['target']}")


if __name__ == "__main__":
    main()
