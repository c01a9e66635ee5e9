"""``shared-autonomy demo``: one episode of a layout with a scripted autonomy, shown as text."""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from shared_autonomy.env import Action, FellerBuncherEnv
from shared_autonomy.env.greedy import greedy_actions
from shared_autonomy.errors import ConfigError


def add_parser(commands: Any) -> None:
    parser = commands.add_parser(
        "demo",
        help="play one episode with a scripted autonomy and print the world at each step",
        description=(
            "Play one episode of a layout with the scripted nearest-goal autonomy, printing the "
            "cell world as text after each step and a summary line at the end."
        ),
    )
    parser.add_argument(
        "--layout", default="paper", help="shipped layout name, or a TOML or YAML file"
    )
    parser.add_argument("--seed", type=int, default=0, help="reset seed")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    if args.seed < 0:
        raise ConfigError(f"--seed {args.seed} must be an integer >= 0")
    env = FellerBuncherEnv(layout=args.layout, render_mode="ansi")
    env.reset(seed=args.seed)
    print(f"layout {env.layout.name!r}: {env.layout.description}\n")
    print(env.render(), "\n")
    total, terminated, truncated = 0.0, False, False
    while not (terminated or truncated):
        action = Action(int(greedy_actions(env.tables, env.state)[0]))
        _, reward, terminated, truncated, info = env.step(action)
        total += float(reward)
        event = " · grabbed" if info["grabbed"] else ""
        event += f" · unloaded {info['unloaded']}" if info["unloaded"] else ""
        timing = f"{info['option']}, {info['duration']:.1f} s"
        print(f"step {info['step']}: {action.name} ({timing}){event}")
        print(env.render(), "\n")
    outcome = "success" if terminated else "truncated"
    print(
        f"summary: {outcome} in {int(env.state.steps[0])} steps, "
        f"{float(np.sum(env.state.elapsed)):.1f} s of option time, task return R1 = {total:.3f}, "
        f"stored {int(env.state.stored[0])}/{env.tables.n_objects}"
    )
    return 0
