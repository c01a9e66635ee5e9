"""Latency of one long-horizon update (shared PPO, paper defaults: minibatch 5, lr 1e-3).

The case of the issue: a 30-step episode just ended and the shared rollout buffer retains
300 human-signalled samples of earlier episodes (four times the default capacity of 75: the
cost of a generous buffer; at the defaults an update sees at most 30 + 75 samples), each
weighted by its priority. The repetitions cycle over three such cases (seeds 0–2), each
starting from its own policy and buffer, so a case's repetitions do the same work. After a
warm-up run of each engine, the table also shows the
same update with torch autograd doing the minibatch steps, measured in the same run, to
show why the update runs on its own compiled engine.

Target: p95 ≤ 100 ms.

    python bench/update_latency.py [--quick] [--json]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
import warnings
from dataclasses import replace

import numpy as np
import torch

from shared_autonomy.buffer import BufferConfig, SharedRolloutBuffer
from shared_autonomy.env import FellerBuncherEnv
from shared_autonomy.env.greedy import greedy_actions
from shared_autonomy.policy import Policy
from shared_autonomy.sppo import SharedPPO, SPPOConfig, UpdateStats
from shared_autonomy.sppo.samples import update_samples
from shared_autonomy.transitions import Source, Transition


def make_episode(
    policy: Policy, n_steps: int, rng: np.random.Generator, lh_step: int
) -> list[Transition]:
    """A protocol-like episode: rated autonomy steps, an override now and then, human
    actions."""
    env = FellerBuncherEnv(random_start=True)
    obs, _ = env.reset(seed=int(rng.integers(1 << 30)))
    out: list[Transition] = []
    while len(out) < n_steps:
        mask = env.action_masks()
        probs = policy.probabilities(obs, mask)
        action = int(np.argmax(probs))
        if rng.random() < 0.15:
            out.append(
                Transition(
                    obs=obs,
                    mask=mask,
                    probs=probs,
                    action=action,
                    source=Source.OVERRIDDEN,
                    behaviour_prob=float(probs[action]),
                    r1=0.0,
                    r2=0.0,
                    r3=0.0,
                    r4=1.0,
                    reward=-16.0,
                    next_obs=obs,
                    terminated=False,
                    truncated=False,
                    lh_step=lh_step,
                    step=len(out),
                    rating=-1,
                    override=True,
                )
            )
            action = int(greedy_actions(env.tables, env.state)[0])
            source, mu = Source.HUMAN, 1.0
        else:
            source, mu = Source.AUTONOMY, float(probs[action])
        next_obs, r1, terminated, truncated, _ = env.step(action)
        r3 = 1.0 if rng.random() < 0.7 else -1.0
        out.append(
            Transition(
                obs=obs,
                mask=mask,
                probs=probs,
                action=action,
                source=source,
                behaviour_prob=mu,
                r1=float(r1),
                r2=0.0,
                r3=r3,
                r4=0.0,
                reward=float(r1) + 8.0 * r3,
                next_obs=next_obs,
                terminated=terminated,
                truncated=truncated,
                lh_step=lh_step,
                step=len(out),
                rating=0 if source is Source.HUMAN else int(r3),
            )
        )
        obs = next_obs
        if terminated or truncated:
            obs, _ = env.reset(seed=int(rng.integers(1 << 30)))
    last = out[-1]
    out[-1] = replace(last, truncated=True)
    return out[:n_steps]


def build_case(retained: int, seed: int) -> tuple[Policy, SharedRolloutBuffer, list[Transition]]:
    rng = np.random.default_rng(seed)
    policy = Policy(obs_dim=47, seed=seed)
    # Room for ``retained`` samples, none ageing out: the priorities still differ (by the
    # signal and the age), so the update weighs them as it would at the defaults.
    buffer = SharedRolloutBuffer(BufferConfig(capacity=retained, min_priority=0.0))
    episode = 0
    while len(buffer.retained) < retained:
        transitions = make_episode(policy, 30, rng, episode)
        buffer.commit(rng.normal(size=len(transitions)), transitions)
        episode += 1
    return policy, buffer, make_episode(policy, 30, rng, episode)


def run_ours(
    policy: Policy, buffer: SharedRolloutBuffer, episode: list[Transition], config: SPPOConfig
) -> tuple[float, UpdateStats]:
    trial_policy = policy.copy()
    trial_buffer = SharedRolloutBuffer(buffer.config)
    trial_buffer.retained = [replace(item) for item in buffer.retained]  # commit ages copies
    start = time.perf_counter()
    stats = SharedPPO(config).update(trial_policy, trial_buffer, episode)
    return time.perf_counter() - start, stats


def run_torch(
    policy: Policy,
    buffer: SharedRolloutBuffer,
    episode: list[Transition],
    config: SPPOConfig,
    epochs: int,
) -> float:
    """The same minibatch steps with torch autograd + torch.optim.Adam, for comparison."""
    ppo = SharedPPO(config)
    trial = policy.copy()
    start = time.perf_counter()
    adv, targets = ppo.advantages(trial, episode)
    retained = list(buffer.retained)
    batch = update_samples(
        config, trial, episode, adv, targets, retained, buffer.priority_weights()
    )
    obs = torch.from_numpy(batch.obs)
    mask = torch.from_numpy(batch.mask)
    action = torch.from_numpy(batch.action)
    a = torch.from_numpy(batch.advantage)
    anchor = torch.from_numpy(batch.anchor)
    w = torch.from_numpy(batch.weight)
    target = torch.from_numpy(batch.target)
    value_weight = torch.from_numpy(batch.value_weight)
    optimiser = torch.optim.Adam(
        trial.net.parameters(), lr=config.learning_rate, eps=config.adam_eps
    )
    gen = np.random.default_rng(0)
    n = len(batch)
    for _ in range(epochs):
        order = gen.permutation(n)
        for lo in range(0, n, config.minibatch_size):
            idx = torch.from_numpy(order[lo : lo + config.minibatch_size])
            logp = trial.torch_log_probs(obs[idx], mask[idx])
            ratio = logp.gather(1, action[idx, None]).squeeze(1).exp() / anchor[idx]
            surr = torch.min(ratio * a[idx], ratio.clamp(0.8, 1.2) * a[idx])
            p = logp.exp()
            entropy = -(p * logp.masked_fill(~mask[idx], 0.0)).sum(1)
            value = trial.torch_values(obs[idx])
            loss = (
                -(w[idx] * surr).mean()
                + config.value_coef * (value_weight[idx] * (value - target[idx]) ** 2).mean()
                - config.entropy_coef * entropy.mean()
            )
            optimiser.zero_grad()
            loss.backward()  # type: ignore[no-untyped-call]
            torch.nn.utils.clip_grad_norm_(trial.net.parameters(), config.max_grad_norm)
            optimiser.step()
    trial.refresh()
    return time.perf_counter() - start


def percentile(values: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(values), q))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repetitions (< 1 min)")
    parser.add_argument("--json", action="store_true", help="print a JSON line at the end")
    parser.add_argument("--retained", type=int, default=300)
    args = parser.parse_args()
    torch.set_num_threads(1)
    repeats = 15 if args.quick else 60
    config = SPPOConfig()
    times, epochs = [], []
    cases = [build_case(args.retained, seed) for seed in range(3)]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        run_ours(*cases[0], config)  # warm-up
        for r in range(repeats):
            seconds, stats = run_ours(*cases[r % len(cases)], config)
            times.append(seconds * 1e3)
            epochs.append(stats.epochs)
    # The worst case: every update runs all max_epochs passes.
    capped = SPPOConfig(target_kl=float("inf"), plateau_tol=0.0)  # no early stop
    worst = [run_ours(*cases[r % 3], capped)[0] * 1e3 for r in range(max(3, repeats // 5))]
    torch_epochs = max(1, round(statistics.median(epochs)))
    run_torch(*cases[0], config, torch_epochs)  # warm-up (its first run was the table's p95)
    torch_times = [run_torch(*cases[r % 3], config, torch_epochs) * 1e3 for r in range(6)]
    n = len(cases[0][2]) + args.retained
    p50, p95 = percentile(times, 50), percentile(times, 95)
    rows = [
        ("ours, converged (default)", f"{statistics.median(epochs):.0f}", p50, p95),
        (
            f"ours, all {config.max_epochs} epochs",
            str(config.max_epochs),
            percentile(worst, 50),
            percentile(worst, 95),
        ),
        (
            "torch autograd, same steps",
            str(torch_epochs),
            percentile(torch_times, 50),
            percentile(torch_times, 95),
        ),
    ]
    print(
        f"One long-horizon update: 30-step episode + {args.retained} retained samples "
        f"= {n} samples, minibatch {config.minibatch_size}, {repeats} repetitions"
    )
    print(f"{'variant':<30} {'epochs':>7} {'p50 ms':>9} {'p95 ms':>9}")
    for name, ep, a, b in rows:
        print(f"{name:<30} {ep:>7} {a:>9.1f} {b:>9.1f}")
    print(
        f"torch / ours (p50, same epochs): {rows[2][2] / p50:.1f}x · target p95 <= 100 ms: "
        f"{'met' if p95 <= 100 else 'NOT met'}"
    )
    if args.json:
        print(
            json.dumps(
                {
                    "p50_ms": round(p50, 2),
                    "p95_ms": round(p95, 2),
                    "all_epochs_p95_ms": round(rows[1][3], 2),
                    "torch_p50_ms": round(rows[2][2], 2),
                    "samples": n,
                }
            )
        )


if __name__ == "__main__":
    main()
