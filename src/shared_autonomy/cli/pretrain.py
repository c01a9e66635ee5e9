"""``shared-autonomy pretrain``: train a base policy π0 by PPO and write its checkpoint."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from shared_autonomy.cli.flags import renamed
from shared_autonomy.errors import ConfigError
from shared_autonomy.files import check_out

if TYPE_CHECKING:  # imported where used: torch is not needed to build the parser
    from shared_autonomy.env.layout import Layout
    from shared_autonomy.pretrain import Evaluation


def add_parser(commands: Any) -> None:
    # Longer than ~60 lines: one declaration per flag, read top to bottom like --help.
    parser = commands.add_parser(
        "pretrain",
        help="train a base policy π0 by PPO on the batched world and write a checkpoint",
        description=(
            "Train the masked actor-critic (2×64, softmax at temperature 5) by PPO on the "
            "batched cell world, with simulated operators giving direct actions now and then "
            "(so π0 learns to read the human-action input), and write one checkpoint file. "
            "Solved = the greedy policy's mean return over 100 episodes from the layout's "
            "start reaches 95% of the planner's optimal return. --degrade F stops early, at "
            "the first evaluation reaching F of the optimum. --suboptimal makes the study's "
            "base policy: PPO without a human (stopped when solved), then the documented "
            "handicap of shared_autonomy.suboptimal (a nearest-first, mid-reach-swing "
            "demonstrator imitated with the paper's §7.1 prior as rank weights): the "
            "deliberately sub-optimal π0 the paper fine-tunes."
        ),
        epilog=(
            "The shipped policies were made with:\n"
            "  shared-autonomy pretrain --seed 0 --suboptimal --out base_policy_paper.pt\n"
            "  shared-autonomy pretrain --seed 0 --steps 500000 --out base_policy_paper_solved.pt"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--layout", default="paper", help="shipped layout name, or a TOML or YAML file"
    )
    parser.add_argument(
        "--encoder",
        default=None,
        help="observation encoder, paper or rich (default: paper; rich with --suboptimal)",
    )
    parser.add_argument(
        "--steps", type=int, default=500_000, help="budget of environment steps (default 500000)"
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the whole run")
    parser.add_argument(
        "--out", type=Path, default=None, help="checkpoint path (default: pretrained_LAYOUT.pt)"
    )
    parser.add_argument(
        "--degrade",
        type=float,
        default=None,
        metavar="F",
        help="stop at the first evaluation reaching F × the optimal return (0 < F < 0.95)",
    )
    parser.add_argument(
        "--suboptimal",
        action="store_true",
        help="the study's base policy: PPO without a human, then the sub-optimal handicap",
    )
    parser.add_argument(
        "--stop-when-solved", action="store_true", help="stop at the first solved evaluation"
    )
    parser.add_argument(
        "--num-envs", type=int, default=None, help="copies stepped together (default 64)"
    )
    parser.add_argument(
        "--rollout-steps", type=int, default=None, help="steps per copy between updates (32)"
    )
    parser.add_argument(
        "--no-operators", action="store_true", help="train without simulated operators"
    )
    parser.add_argument(
        "--fixed-start", action="store_true", help="train from the layout's start only"
    )
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from shared_autonomy.pretrain import PretrainConfig, optimal_agreement, pretrain

    if args.suboptimal:
        return _run_suboptimal(args)
    defaults = PretrainConfig()
    try:
        config = _config(args, defaults)
    except ConfigError as error:
        raise renamed(error, _FLAGS) from None
    _check_world(config.layout, config.encoder)
    layout_name = Path(str(args.layout)).stem
    out = _checkpoint_out(args.out or Path(f"pretrained_{layout_name}.pt"))
    console = Console(stderr=True)
    columns = (
        TextColumn("[bold]pretrain[/bold] {task.fields[layout]}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("steps · greedy return {task.fields[share]}"),
        TimeElapsedColumn(),
    )
    with Progress(*columns, console=console, transient=False) as bar:
        task = bar.add_task("train", total=config.total_steps, layout=layout_name, share="–")

        def progress(steps: int, evaluation: Evaluation | None) -> None:
            share = "–" if evaluation is None else f"{100 * evaluation.fraction:.1f}% of optimal"
            bar.update(task, completed=min(steps, config.total_steps), share=share)

        with _nothing_written_if_interrupted(out):
            result = pretrain(config, progress)
    agreement = optimal_agreement(result.policy, config.layout)
    metadata = {**result.metadata(), "optimal_agreement": agreement}
    result.policy.save(out, metadata=metadata)
    fraction = result.final_return / result.optimal_return
    status = "solved" if result.solved else "not solved"
    if args.degrade is not None:
        status = f"stopped at {args.degrade:.0%} target" if result.reached_target else status
    print(
        f"wrote {out}: {status}; greedy return {result.final_return:.3f} = {fraction:.1%} of the "
        f"optimal {result.optimal_return:.3f}; optimal action in {agreement:.0%} of task states; "
        f"{result.env_steps} env steps in {result.train_s:.1f} s of training"
    )
    if args.degrade is not None and not result.reached_target:
        print(f"warning: the --degrade {args.degrade} target was not reached within the budget")
    return 0


def _run_suboptimal(args: argparse.Namespace) -> int:
    from shared_autonomy.suboptimal import HabitConfig, pretrain_suboptimal

    given = [
        flag
        for flag, value in (
            ("--degrade", args.degrade is not None),
            ("--no-operators", args.no_operators),
            ("--fixed-start", args.fixed_start),
            ("--num-envs", args.num_envs is not None),
            ("--rollout-steps", args.rollout_steps is not None),
        )
        if value
    ]
    if given:
        raise ConfigError(
            "--suboptimal is a whole recipe (no operators, random starts, 64 × 32 steps per "
            f"update, stop when solved): drop {', '.join(given)}"
        )
    from shared_autonomy.pretrain import PretrainConfig

    try:  # the recipe's checks, before training
        PretrainConfig(seed=args.seed, total_steps=args.steps)
    except ConfigError as error:
        raise renamed(error, _FLAGS) from None
    habit = HabitConfig()
    layout = _check_world(args.layout, args.encoder or "rich")
    out = _checkpoint_out(args.out or Path(f"pretrained_{layout.name}.pt"))
    status = Console(stderr=True).status("pre-training without a human, then the handicap")
    with status, _nothing_written_if_interrupted(out):
        result = pretrain_suboptimal(
            args.layout,
            seed=args.seed,
            encoder=args.encoder or "rich",
            total_steps=args.steps,
            habit=habit,
        )
    result.policy.save(out, metadata=result.metadata(layout, habit))
    prior = ", ".join(f"{p:.3f}" for p in result.report.start_prior)
    outcome = "succeeds" if result.greedy_success else "does NOT succeed"
    print(
        f"wrote {out}: prior at the start [{prior}]; the greedy episode {outcome} in "
        f"{result.greedy_steps} steps ({result.greedy_steps / result.optimal_steps:.2f}× the "
        f"planner's {result.optimal_steps}); PPO {result.pretrain_steps} env steps"
        f"{'' if result.pretrain_solved else ' (not solved within --steps)'}"
    )
    return 0


def _check_world(layout: str, encoder: str) -> Layout:
    """The layout (returned) and the encoder exist, before the progress bar is drawn."""
    from shared_autonomy.env import get_encoder, load_layout

    world = load_layout(layout)
    try:
        get_encoder(encoder)
    except ConfigError as error:
        raise ConfigError(f"--encoder: {error}") from None
    return world


@contextmanager
def _nothing_written_if_interrupted(out: Path) -> Iterator[None]:
    """Ctrl-C during training: say that nothing was written (a run does not resume)."""
    try:
        yield
    except KeyboardInterrupt:
        kept = "left as it was" if out.exists() else "not written"
        print(
            f"pretrain: interrupted before training ended; {str(out)!r} {kept}. A pre-training "
            "run does not resume: rerun the command (the same seed trains the same policy)",
            file=sys.stderr,
        )
        raise


def _checkpoint_out(path: Path) -> Path:
    """``--out`` as the checkpoint to write: an existing file is replaced only if it is a
    checkpoint (a study file or a database there was overwritten)."""
    from shared_autonomy.policy import CheckpointError, Policy

    out = check_out(path, example="pi0.pt")
    if out.is_file():
        try:
            Policy.load(out)
        except CheckpointError:
            raise ConfigError(
                f"--out {str(out)!r} exists and is not a policy checkpoint: give a new file "
                "name; pretrain replaces only a checkpoint"
            ) from None
    return out


_FLAGS = {
    "PretrainConfig.total_steps": "--steps",
    "PretrainConfig.num_envs": "--num-envs",
    "PretrainConfig.rollout_steps": "--rollout-steps",
    "PretrainConfig.degrade": "--degrade",
}
"""The recipe's fields the flags set, by the name its checks give them."""


def _config(args: argparse.Namespace, defaults: Any) -> Any:
    """The pre-training recipe the flags describe (``defaults`` where they say nothing)."""
    from shared_autonomy.pretrain import OperatorModelConfig, PretrainConfig

    return PretrainConfig(
        layout=args.layout,
        encoder=args.encoder or "paper",
        total_steps=args.steps,
        num_envs=defaults.num_envs if args.num_envs is None else args.num_envs,
        rollout_steps=defaults.rollout_steps if args.rollout_steps is None else args.rollout_steps,
        seed=args.seed,
        degrade=args.degrade,
        stop_at_target=args.stop_when_solved,
        random_start=not args.fixed_start,
        operator=OperatorModelConfig(enabled=not args.no_operators),
    )
