"""Speed of the simulated Kinova Jaco backend: wall time and simulated time of each call.

Plays greedy episodes of the cell world on the MuJoCo backend, overriding (``undo``) every
fifth move (every second one in a second paper episode) as the per-step session would, and
times every call: the simulated duration of the motion, the wall time it took, and the
real-time factor (simulated seconds per wall second). The same decisions run in the same
process on the instant grid backend and on the MuJoCo backend with rendering (a 320×240
frame every 0.5 simulated seconds, as ``robot-demo`` does), for comparison.

Target: real-time factor ≥ 10 without rendering.

    python bench/robot_moves.py [--quick] [--json]
"""

from __future__ import annotations

import argparse
import functools
import json
import time
from collections import defaultdict
from collections.abc import Callable
from typing import Any

import numpy as np

from shared_autonomy.env import FellerBuncherEnv
from shared_autonomy.env.greedy import greedy_actions
from shared_autonomy.robot import GridBackend, MoveOutcome
from shared_autonomy.robot.backend import CellBackend
from shared_autonomy.robot.mujoco_jaco import JacoConfig, MujocoJacoBackend

TARGET_RTF = 10.0


def play(robot: CellBackend, layout: str, undo_every: int) -> list[tuple[str, MoveOutcome, float]]:
    """One greedy episode; returns ``(kind, outcome, wall seconds)`` for every call."""
    env = FellerBuncherEnv(layout=layout)
    env.reset(seed=0)
    calls: list[tuple[str, MoveOutcome, float]] = []

    def timed(kind: str, call: Callable[[], MoveOutcome]) -> None:
        began = time.perf_counter()
        outcome = call()
        calls.append((kind, outcome, time.perf_counter() - began))

    timed("home", robot.home)
    done, moves = False, 0
    while not done:
        snapshot = env.snapshot()
        before = env.cell
        _, _, terminated, truncated, info = env.step(int(greedy_actions(env.tables, env.state)[0]))
        after = info["cell"]
        kind = "move (arc, O1)" if before[0] == after[0] else "move (radial)"
        timed(kind, functools.partial(robot.move, before, after))
        if info["grabbed"]:
            timed("grab (O2)", functools.partial(robot.grab, after))
        if info["unloaded"]:
            timed("release (O2)", functools.partial(robot.release, after))
        moves += 1
        if moves % undo_every == 0 and not (terminated or truncated):
            timed("undo", robot.undo)
            env.restore(snapshot)
            continue
        done = terminated or truncated
    return calls


def summarise(calls: list[tuple[str, MoveOutcome, float]]) -> dict[str, dict[str, float]]:
    groups: dict[str, list[tuple[MoveOutcome, float]]] = defaultdict(list)
    for kind, outcome, wall in calls:
        groups[kind].append((outcome, wall))
        groups["all calls"].append((outcome, wall))
    table = {}
    for kind, rows in groups.items():
        sim = sum(o.duration_s for o, _ in rows)
        wall = sum(w for _, w in rows)
        table[kind] = {
            "n": len(rows),
            "sim_s_per_call": sim / len(rows),
            "wall_ms_per_call": 1000 * wall / len(rows),
            "rtf": sim / wall if wall > 0 else float("inf"),
            "max_error_mm": max(o.error_mm for o, _ in rows),
        }
    return table


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="one episode (under a minute)")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON last")
    args = parser.parse_args()
    episodes = (
        [("paper", 5)] if args.quick else [("paper", 5), ("paper", 2), ("lab", 5), ("wide", 5)]
    )

    runs: dict[str, list[tuple[str, MoveOutcome, float]]] = {"mujoco": [], "grid": [], "render": []}
    frames = [0]
    for layout, undo_every in episodes:
        jaco = MujocoJacoBackend(layout)
        runs["mujoco"] += play(jaco, layout, undo_every)
        runs["grid"] += play(GridBackend(layout), layout, undo_every)
        if (layout, undo_every) == episodes[0]:
            settings = JacoConfig(image_width=320, image_height=240)
            shown = MujocoJacoBackend(
                layout,
                settings=settings,
                on_frame=lambda _: frames.__setitem__(0, frames[0] + 1),
                frame_period=0.5,
            )
            runs["render"] += play(shown, layout, undo_every)
            shown.close()

    table = summarise(runs["mujoco"])
    print(
        f"MuJoCo Jaco backend, no rendering — {len(episodes)} episode(s): "
        + ", ".join(f"{lay} (undo every {u} moves)" for lay, u in episodes)
    )
    print(f"{'call':<16}{'n':>5}{'sim s/call':>12}{'wall ms/call':>14}{'RTF':>8}{'max err mm':>12}")
    for kind in sorted(table, key=lambda k: (k == "all calls", k)):
        row = table[kind]
        print(
            f"{kind:<16}{row['n']:>5}{row['sim_s_per_call']:>12.2f}{row['wall_ms_per_call']:>14.1f}"
            f"{row['rtf']:>8.1f}{row['max_error_mm']:>12.2f}"
        )

    overall = table["all calls"]
    rendered = summarise(runs["render"])["all calls"]
    grid = summarise(runs["grid"])["all calls"]
    print("\nSame decisions, side by side (wall time per call; RTF = simulated s / wall s)")
    print(f"{'backend':<34}{'wall ms/call':>14}{'RTF':>8}{'RTF / target':>14}")
    print(f"{'grid (instant)':<34}{grid['wall_ms_per_call']:>14.3f}{'—':>8}{'—':>14}")
    print(
        f"{'mujoco, no rendering':<34}{overall['wall_ms_per_call']:>14.1f}{overall['rtf']:>8.1f}"
        f"{overall['rtf'] / TARGET_RTF:>14.2f}"
    )
    print(
        f"{'mujoco, 320x240 frame / 0.5 sim s':<34}{rendered['wall_ms_per_call']:>14.1f}"
        f"{rendered['rtf']:>8.1f}{rendered['rtf'] / TARGET_RTF:>14.2f}"
    )
    ratio = overall["wall_ms_per_call"] / max(grid["wall_ms_per_call"], 1e-9)
    verdict = "meets" if overall["rtf"] >= TARGET_RTF else "MISSES"
    print(
        f"\nreal-time factor without rendering {overall['rtf']:.1f} {verdict} the target ≥ "
        f"{TARGET_RTF:.0f}; MuJoCo costs {ratio:,.0f}× the grid's wall time per call; "
        f"{frames[0]} frames rendered"
    )
    if args.json:
        figures: dict[str, Any] = {
            "calls": {k: {m: round(v, 4) for m, v in row.items()} for k, row in table.items()},
            "rtf_no_render": round(overall["rtf"], 3),
            "rtf_render": round(rendered["rtf"], 3),
            "grid_wall_ms_per_call": round(grid["wall_ms_per_call"], 5),
            "target_rtf": TARGET_RTF,
            "meets_target": bool(overall["rtf"] >= TARGET_RTF),
            "max_error_mm": round(float(np.max([o.error_mm for _, o, _ in runs["mujoco"]])), 3),
        }
        print(json.dumps(figures))


if __name__ == "__main__":
    main()
