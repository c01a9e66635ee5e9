"""``shared-autonomy robot-demo``: one episode executed by the simulated Kinova Jaco arm.

The autonomy decides on the cell world; every executed action becomes a move of the arm,
every grab a ``grab`` and every unload a ``release`` (Block VIII). Writes PNG frames after
each call, an animated GIF of the whole episode, and a per-move table (``moves.csv``) of
target, reached cell, end-effector error and duration; prints the table and a summary.

Decisions are the argmax of a policy's masked probabilities: ``--policy CHECKPOINT`` when
given, else the layout's shipped base policy π0; ``--scripted`` (or a layout without a
shipped policy) uses the nearest-goal autonomy
(:func:`shared_autonomy.env.greedy.greedy_actions`) instead. The output says which.
"""

from __future__ import annotations

import argparse
import csv
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from shared_autonomy.cli.flags import renamed
from shared_autonomy.env import Action, FellerBuncherEnv
from shared_autonomy.env.greedy import greedy_actions
from shared_autonomy.errors import ConfigError
from shared_autonomy.robot.backend import MoveOutcome

if TYPE_CHECKING:
    from shared_autonomy.robot.mujoco_jaco import MujocoJacoBackend

Decide = Callable[[FellerBuncherEnv], int]


def add_parser(commands: Any) -> None:
    parser = commands.add_parser(
        "robot-demo",
        help="play one episode on the simulated Kinova Jaco arm (MuJoCo) and save frames",
        description=(
            "Play one episode of a layout on the simulated Kinova Jaco arm: each decision of "
            "the autonomy is executed as an arm motion (inverse kinematics, jerk-limited "
            "trajectory, servo tracking). Writes PNG frames, an animated GIF and moves.csv to "
            "--out, and prints the per-move table. Needs the 'robot' extra: "
            "pip install 'shared-autonomy[robot]'."
        ),
    )
    parser.add_argument("--out", type=Path, default=Path("robot-demo"), help="output folder")
    parser.add_argument(
        "--layout", default="paper", help="shipped layout name, or a TOML or YAML file"
    )
    parser.add_argument(
        "--policy",
        type=Path,
        default=None,
        metavar="CHECKPOINT",
        help="policy checkpoint to decide with (default: the layout's shipped base policy)",
    )
    parser.add_argument(
        "--scripted",
        action="store_true",
        help="decide with the scripted nearest-goal autonomy instead of a policy",
    )
    parser.add_argument("--seed", type=int, default=0, help="reset seed of the cell world")
    parser.add_argument(
        "--max-steps",
        type=int,
        default=None,
        help="stop after this many actions (default: layout's)",
    )
    parser.add_argument(
        "--frame-period",
        type=float,
        default=0.5,
        help="simulated seconds between GIF frames (default 0.5; 0 disables the GIF)",
    )
    parser.add_argument(
        "--size", default="480x360", help="frame size WIDTHxHEIGHT in pixels (default 480x360)"
    )
    parser.set_defaults(run=run)


def _size(text: str) -> tuple[int, int]:
    try:
        width, height = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ConfigError(f"--size {text!r} must look like 480x360 (WIDTHxHEIGHT)") from None
    if not (16 <= width <= 1920 and 16 <= height <= 1080):
        raise ConfigError(f"--size {text!r}: width and height must be within 16..1920 x 16..1080")
    return width, height


def _autonomy(args: argparse.Namespace) -> tuple[Decide, str, str]:
    """The decision rule, a description of it, and the encoder it reads."""
    from shared_autonomy.env.layout import load_layout
    from shared_autonomy.policy import SHIPPED_POLICIES, Policy, load_base_policy

    if args.scripted and args.policy is not None:
        raise ConfigError("--scripted and --policy exclude each other: give one of them")
    layout_name = load_layout(args.layout).name
    shipped = (layout_name, "suboptimal") in SHIPPED_POLICIES
    if args.scripted or (args.policy is None and not shipped):

        def scripted(env: FellerBuncherEnv) -> int:
            return int(greedy_actions(env.tables, env.state)[0])

        why = "--scripted" if args.scripted else f"no base policy ships for {layout_name!r}"
        return scripted, f"scripted nearest-goal autonomy (env.greedy; {why})", "paper"
    if args.policy is not None:
        if Path(args.policy).is_dir():
            raise ConfigError(f"--policy {str(args.policy)!r} is a folder: give a checkpoint file")
        policy = Policy.load(args.policy)
        if str(policy.layout_name) != layout_name:
            raise ConfigError(
                f"--policy {str(args.policy)!r} was trained on layout {policy.layout_name!r}, "
                f"not {layout_name!r}: pass --layout {policy.layout_name} (its file, for a "
                "layout of your own) or another checkpoint"
            )
        described = f"policy {str(args.policy)!r} (argmax of π0)"
    else:
        policy = load_base_policy(layout_name)
        described = f"the shipped base policy of {layout_name!r} (argmax of π0)"

    def learned(env: FellerBuncherEnv) -> int:
        probs: NDArray[np.float64] = policy.probabilities(env.observe(), env.action_masks())
        return int(np.argmax(probs))

    return learned, described, str(policy.encoder_name)


def run(args: argparse.Namespace) -> int:
    from shared_autonomy.robot.mujoco_jaco import JacoConfig, MujocoJacoBackend

    width, height = _size(args.size)
    period = args.frame_period
    if not (math.isfinite(period) and 0 <= period <= 60):
        raise ConfigError(
            f"--frame-period {period} must be 0 (no GIF) or a period in seconds up to 60"
        )
    if args.seed < 0:
        raise ConfigError(f"--seed {args.seed} must be an integer >= 0")
    out: Path = args.out
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {str(out)!r} is a file: give a folder for the frames")
    decide, described, encoder = _autonomy(args)
    try:
        env = FellerBuncherEnv(layout=args.layout, encoder=encoder, max_steps=args.max_steps)
    except ConfigError as error:
        raise renamed(error, {"max_steps =": "--max-steps"}) from None
    env.reset(seed=args.seed)
    frames: list[NDArray[np.uint8]] = []
    settings = JacoConfig(image_width=width, image_height=height)
    robot = MujocoJacoBackend(
        env.layout,
        settings=settings,
        on_frame=frames.append if args.frame_period > 0 else None,
        frame_period=args.frame_period or 1.0,
    )
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise ConfigError(f"--out {str(out)!r}: cannot create the folder ({error})") from None
    for stale in [*out.glob("frame_*.png"), out / "episode.gif", out / "moves.csv"]:
        stale.unlink(missing_ok=True)  # an earlier run's frames would read as this one's
    print(f"layout {env.layout.name!r} on the simulated Kinova Jaco (MuJoCo)")
    print(f"autonomy: {described}")
    try:
        played = _play(env, robot, decide, out)
    finally:
        robot.close()
    _write_table(played.rows, out / "moves.csv")
    if frames:
        _save_gif(frames, out / "episode.gif", args.frame_period)
    _print_table(played.rows)
    _print_summary(env, played)
    gif = f", {out / 'episode.gif'} ({len(frames)} frames)" if frames else ""
    print(f"wrote {len(played.pictures)} PNG frames, {out / 'moves.csv'}{gif}")
    return 0


@dataclass(frozen=True)
class _Played:
    """What one episode on the arm left behind."""

    rows: list[tuple[int, str, MoveOutcome]]
    """Every arm call: the env step, the action's name and the call's outcome."""
    pictures: list[Path]
    """The PNG written after each call."""
    terminated: bool
    """The episode ended in success (else it was truncated)."""
    stored: int
    """Objects at the storage cell at the end, as measured in MuJoCo."""
    wall: float
    """Wall time of the episode, rendering included, s."""


def _play(env: FellerBuncherEnv, robot: MujocoJacoBackend, decide: Decide, out: Path) -> _Played:
    """Run one episode, each executed action an arm call, with a PNG after every call."""
    rows: list[tuple[int, str, MoveOutcome]] = []
    pictures: list[Path] = []
    began = time.perf_counter()

    def record(step: int, action: str, outcome: MoveOutcome) -> None:
        rows.append((step, action, outcome))
        picture = out / f"frame_{len(rows):03d}.png"
        _save_png(robot.render(), picture)
        pictures.append(picture)

    record(0, "-", robot.home())
    terminated = truncated = False
    while not (terminated or truncated):
        before = env.cell
        action = Action(decide(env))
        _, _, terminated, truncated, info = env.step(action)
        step = int(info["step"])
        record(step, action.name, robot.move(before, info["cell"]))
        if info["grabbed"]:
            record(step, action.name, robot.grab(info["cell"]))
        if info["unloaded"]:
            record(step, action.name, robot.release(info["cell"]))
    wall = time.perf_counter() - began
    stored = robot.measured_object_cells().count(env.layout.storage)
    return _Played(rows, pictures, terminated, stored, wall)


def _print_summary(env: FellerBuncherEnv, played: _Played) -> None:
    rows = played.rows
    simulated = sum(o.duration_s for _, _, o in rows)
    outcome = "success" if played.terminated else "truncated"
    print(
        f"\nsummary: {outcome} in {int(env.state.steps[0])} actions, {len(rows)} arm calls, "
        f"{simulated:.1f} s simulated in {played.wall:.1f} s wall (incl. rendering); max error "
        f"{max(o.error_mm for _, _, o in rows):.2f} mm; objects at storage (measured in "
        f"MuJoCo): {played.stored}/{len(env.layout.objects)}"
    )


def _write_table(rows: list[tuple[int, str, MoveOutcome]], path: Path) -> None:
    with path.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle)
        writer.writerow(
            [
                "step",
                "action",
                "call",
                "target_r",
                "target_theta",
                "cell_r",
                "cell_theta",
                "reached",
                "error_mm",
                "duration_s",
                "objects",
            ]
        )
        for step, action, o in rows:
            writer.writerow(
                [
                    step,
                    action,
                    o.motion.value,
                    *o.target,
                    *o.cell,
                    int(o.reached),
                    f"{o.error_mm:.3f}",
                    f"{o.duration_s:.3f}",
                    " ".join(map(str, o.objects)),
                ]
            )


def _print_table(rows: list[tuple[int, str, MoveOutcome]]) -> None:
    print(
        f"\n{'step':>4} {'act':>3} {'call':<7} {'target':>8} {'reached':>8} "
        f"{'error mm':>8} {'time s':>6}"
    )
    for step, action, o in rows:
        target = f"[{o.target[0]},{o.target[1]}]"
        cell = f"[{o.cell[0]},{o.cell[1]}]" + ("" if o.reached else "!")
        print(
            f"{step:>4} {action:>3} {o.motion.value:<7} {target:>8} {cell:>8} "
            f"{o.error_mm:>8.2f} {o.duration_s:>6.2f}"
        )


def _save_png(frame: NDArray[np.uint8], path: Path) -> None:
    from PIL import Image

    Image.fromarray(frame).save(path)


def _save_gif(frames: list[NDArray[np.uint8]], path: Path, period: float) -> None:
    from PIL import Image

    images = [Image.fromarray(f) for f in frames]
    images[0].save(
        path,
        save_all=True,
        append_images=images[1:],
        duration=max(20, int(period * 1000)),
        loop=0,
        optimize=True,
    )
