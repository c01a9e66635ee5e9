"""``shared-autonomy power``: how many participants a study needs, by simulation."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from shared_autonomy.cli.study import add_protocol_arguments
from shared_autonomy.errors import ConfigError


def add_parser(commands: Any) -> None:
    parser = commands.add_parser(
        "power",
        help="simulation-based power analysis: participants needed per hypothesis and test",
        description=(
            "Run the study protocol R times per participant count with simulated participants "
            "(independent seeds from --seed), analyse each replicate with the same RM-ANOVA / "
            "Holm pipeline as `analyze`, and report how often each hypothesis and test comes "
            "out significant, with exact 95 % intervals, beside the analytic RM-ANOVA power. "
            "Writes power.json, power.csv and power.png into --out. Rerun the same command to "
            "continue an interrupted analysis."
        ),
    )
    parser.add_argument(
        "--participants",
        default="6,10,16,24",
        help="participant counts, comma-separated, each at least 2 (default 6,10,16,24)",
    )
    parser.add_argument("--replicates", type=int, default=20, help="studies per count (20)")
    parser.add_argument("--study", metavar="FILE", help="study settings (TOML), e.g. with the "
                        "[population] that `calibrate` wrote from pilot data")  # fmt: skip
    add_protocol_arguments(parser, seed="seed every replicate's seed derives from (0)")
    parser.add_argument(
        "--hypotheses",
        help="hypotheses drawn in the figure (default: every one the protocol can judge)",
    )
    parser.add_argument(
        "--pairs", choices=("paper", "all"), default="paper", help="post-hoc pairs, as analyze"
    )
    parser.add_argument(
        "--steps",
        choices=("all", "none"),
        default="all",
        help="store every protocol step of each replicate (all) or only what the tests read",
    )
    parser.add_argument(
        "--keep-databases",
        action="store_true",
        help="keep each replicate's study database (default: removed once its tests are stored)",
    )
    parser.add_argument("--out", default="runs/power", help="output folder (default runs/power)")
    parser.add_argument("--workers", type=int, default=1, help="replicates at once (default 1)")
    parser.add_argument(
        "--backend", choices=("process", "ray"), default="process", help="parallel engine"
    )
    parser.add_argument("--ray-address", help="join this Ray cluster (with --backend ray)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(run=run)


def _counts(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(part) for part in text.split(",") if part.strip())
    except ValueError:
        raise ConfigError(
            f"--participants {text!r} must be comma-separated whole numbers, e.g. 6,10,16,24"
        ) from None


def run(args: argparse.Namespace) -> int:
    from shared_autonomy.cli.study import check_ray_address, config_from_args
    from shared_autonomy.power import PowerConfig, run_power

    check_ray_address(args)
    study = config_from_args(argparse.Namespace(**{**vars(args), "participants": None}))
    hypotheses = tuple(h.strip() for h in (args.hypotheses or "").split(",") if h.strip())
    config = PowerConfig(
        study=study,
        participants=_counts(args.participants),
        replicates=args.replicates,
        steps=args.steps,
        hypotheses=hypotheses,
        pairs=args.pairs,
        keep_databases=args.keep_databases,
    )
    print(
        f"power analysis: {config.replicates} replicates × participants "
        f"{','.join(map(str, config.participants))} of {len(study.experiments)} experiments × "
        f"{study.episodes} episodes, layout {study.layout!r}, seed {study.seed}"
    )
    print(f"output: {args.out}  (rerun the same command to continue)")
    try:
        if args.quiet:
            outcome = run_power(config, args.out, args.workers, args.backend, args.ray_address)
        else:
            outcome = _with_bar(config, args)
    except KeyboardInterrupt:
        stored = len(list((Path(args.out) / "replicates").glob("r*.json")))
        print(
            f"interrupted: {stored} of {config.replicates} replicates are stored in {args.out}; "
            "rerun the same command to continue"
        )
        return 130
    print(f"{outcome.ran} replicates run, {config.replicates - outcome.ran} read back")
    print(_table(outcome.result))
    for path in outcome.files:
        print(f"wrote {path}")
    return 0


def _with_bar(config: Any, args: argparse.Namespace) -> Any:
    from shared_autonomy.cli.bars import progress_bars
    from shared_autonomy.power import run_power

    bars = progress_bars()
    task = bars.add_task("replicates", total=config.replicates)

    def progress(done: int, total: int) -> None:
        bars.start()  # at the first report, once the workers are up (they fork before it)
        bars.update(task, completed=done, total=total)

    try:
        return run_power(config, args.out, args.workers, args.backend, args.ray_address, progress)
    finally:
        bars.stop()


def _table(result: Any) -> str:
    """The hypotheses' power and the first-step ANOVAs' (simulated / analytic) per count."""
    step = result.config.lh_steps[0]
    tests = [*result.config.hypotheses]
    tests += [t for t in result.tests if t.startswith("anova/") and t.endswith(f"/lh{step}")]
    width = max(len(t) for t in tests) + 2
    header = "".join(f"{f'n={s.participants}':>16}" for s in result.settings)
    lines = [f"{'test':<{width}}{header}"]
    for test in tests:
        cells = []
        for s in result.settings:
            analytic = s.analytic.get(test)
            extra = "" if analytic is None else f" ({analytic:.2f})"
            cells.append(f"{s.power(test):.2f}{extra}".rjust(16))
        lines.append(f"{test:<{width}}" + "".join(cells))
    lines.append("power = share of replicates significant; (analytic RM-ANOVA power)")
    return "\n".join(lines)
