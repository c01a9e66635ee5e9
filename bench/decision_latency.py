"""Latency of the full per-step decision, against Stable-Baselines3's ``model.predict``.

"The decision" is what the protocol does before showing a proposal: encode the state, π0's
probabilities (numpy path), the SHFT posterior of the open short-horizon step (EXP-5, the
most work), the proposal and the operator's prompt (world view, allowed channels). SB3's
``PPO.predict`` on the same observation, with the same 2×64 MLP, is the reference.
Target: p99 ≤ 100 µs and ≥ 4× faster than ``predict`` at p99.

    python bench/decision_latency.py [--quick] [--json]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from shared_autonomy.channels import EXPERIMENTS, Allowed, Moment, Prompt
from shared_autonomy.env import Action, FellerBuncherEnv
from shared_autonomy.operators import ScriptedOperator
from shared_autonomy.policy import load_base_policy
from shared_autonomy.session import Session

TARGET_P99_US = 100.0
TARGET_SPEEDUP = 4.0


def percentiles(samples: list[float]) -> tuple[float, float]:
    values = np.array(samples) * 1e6
    return float(np.percentile(values, 50)), float(np.percentile(values, 99))


def ours(n: int) -> list[float]:
    policy = load_base_policy("paper")
    env = FellerBuncherEnv(encoder=policy.encoder_name)
    session = Session(env, policy, ScriptedOperator(), EXPERIMENTS["EXP-5"])
    session.reset(seed=0)
    session._human_acted(int(Action.L))  # the §7.1 moment: a short-horizon step is open
    samples = []
    for _ in range(n):
        start = time.perf_counter()
        decision = session.decide()
        Prompt(
            Moment.PROPOSAL,
            Allowed(rating=True, override=True),
            session.world_view(),
            "EXP-5",
            0,
            0,
            proposal=decision.proposal,
            proposed_by=decision.source.value,
            probs=decision.probs,
            prior=decision.prior,
            goal=decision.goal,
        )
        samples.append(time.perf_counter() - start)
    return samples


def sb3(n: int) -> list[float]:
    import torch
    from stable_baselines3 import PPO

    torch.set_num_threads(1)
    env = FellerBuncherEnv(encoder=load_base_policy("paper").encoder_name)  # ours reads it too
    model = PPO("MlpPolicy", env, policy_kwargs={"net_arch": [64, 64]}, device="cpu", seed=0)
    obs, _ = env.reset(seed=0)
    samples = []
    for _ in range(n):
        start = time.perf_counter()
        model.predict(obs, deterministic=True)
        samples.append(time.perf_counter() - start)
    return samples


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer repetitions")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON last")
    args = parser.parse_args()
    n = 2_000 if args.quick else 20_000
    ours(200), sb3(200)  # warm-up
    o50, o99 = percentiles(ours(n))
    s50, s99 = percentiles(sb3(n))
    figures = {
        "ours_p50_us": o50,
        "ours_p99_us": o99,
        "sb3_p50_us": s50,
        "sb3_p99_us": s99,
        "speedup_p99": s99 / o99,
    }
    print(f"per-step decision latency ({n:,} decisions each)")
    print(f"{'path':<34}{'p50 µs':>10}{'p99 µs':>10}{'× ours p99':>12}")
    print(f"{'ours: encode+π0+SHFT+prompt':<34}{o50:>10.1f}{o99:>10.1f}{1.0:>12.2f}")
    print(f"{'SB3 PPO.predict':<34}{s50:>10.1f}{s99:>10.1f}{s99 / o99:>12.2f}")
    met = o99 <= TARGET_P99_US and s99 / o99 >= TARGET_SPEEDUP
    print(
        f"target p99 ≤ {TARGET_P99_US:.0f} µs and ≥ {TARGET_SPEEDUP:.0f}× faster than predict: "
        + ("met" if met else "NOT met")
    )
    if args.json:
        print(json.dumps({k: round(v, 2) for k, v in figures.items()}))


if __name__ == "__main__":
    main()
