"""``shared-autonomy calibrate``: the simulated participants' population, from figures or people.

See :mod:`shared_autonomy.calibration`. The shipped default population is remade by
``shared-autonomy calibrate --out population.toml`` (the paper's EXP-1 at LH step 1).
"""

from __future__ import annotations

import argparse
import shlex
from typing import TYPE_CHECKING, Any

from shared_autonomy.errors import ConfigError

if TYPE_CHECKING:
    from shared_autonomy.calibration import Evaluation, SearchConfig

_SEARCH_FLAGS = ("target", "fit", "lh_step", "participants", "seeds", "maxfev", "study")


def add_parser(commands: Any) -> None:
    parser = commands.add_parser(
        "calibrate",
        help="fit the simulated participants' population to target figures or to real people",
        description=(
            "Write a [population] section for a study file. From target figures (default: the "
            "paper's EXP-1 at LH step 1, satisfaction 0.423 and override_rate 0.073), Nelder-Mead "
            "moves the share of slew-first people (arc_first_share) and the centre of the "
            "override_propensity range until simulated studies match (--fit picks another "
            "lever). With --from-db, every human participant recorded by `serve` is "
            "fitted by maximum likelihood and the population is drawn around them."
        ),
    )
    parser.add_argument("--out", required=True, metavar="FILE", help="the TOML file to write")
    parser.add_argument(
        "--target",
        action="append",
        metavar="EXP:METRIC=VALUE",
        help="a figure to match, e.g. EXP-1:satisfaction=0.423 (repeat it; metrics: "
        "satisfaction, override_rate, satisfaction_per_length, override_rate_per_length; "
        "default the paper's EXP-1 satisfaction and override_rate)",
    )
    parser.add_argument(
        "--fit",
        action="append",
        metavar="METRIC=PARAMETER",
        help="fit this population parameter to a target's metric (repeat it): satisfaction="
        "arc_first_share (default) or satisfaction=leniency; override_rate=override_propensity",
    )
    parser.add_argument(
        "--lh-step", type=int, metavar="N", help="LH step of the targets (default 1)"
    )
    parser.add_argument(
        "--participants", type=int, metavar="N", help="simulated people per seed (default 30)"
    )
    parser.add_argument(
        "--seeds", metavar="S,S,…", help="study seeds of every evaluation (default 0,1,2)"
    )
    parser.add_argument(
        "--maxfev", type=int, metavar="N", help="most evaluations of the search (default 40)"
    )
    parser.add_argument(
        "--study", metavar="FILE", help="study settings to calibrate under (layout, policy, …)"
    )
    parser.add_argument(
        "--workers", type=int, default=1, metavar="N", help="seeds simulated at once (default 1)"
    )
    parser.add_argument(
        "--from-db", metavar="DB", help="fit the human participants of this study database"
    )
    parser.add_argument(
        "--layout",
        metavar="FILE",
        help="with --from-db: the study's layout file, if it is not a shipped one",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress")
    parser.set_defaults(run=run)


def _seeds(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(part) for part in text.split(","))
    except ValueError:
        raise ConfigError(
            f"--seeds {text!r} must be distinct integers >= 0 separated by commas, e.g. 0,1,2"
        ) from None


def _fit(text: str) -> tuple[str, str]:
    metric, equals, parameter = text.partition("=")
    if not equals or not metric.strip() or not parameter.strip():
        raise ConfigError(
            f"--fit {text!r} is malformed: give METRIC=PARAMETER, e.g. satisfaction=leniency"
        )
    return metric.strip(), parameter.strip()


def settings_from_args(args: argparse.Namespace) -> SearchConfig:
    from shared_autonomy.calibration import PAPER_EXP1, SearchConfig, parse_target
    from shared_autonomy.study.config import StudyConfig, load_study_config

    targets = tuple(parse_target(t) for t in args.target) if args.target else PAPER_EXP1
    values: dict[str, Any] = {
        "lh_step": args.lh_step,
        "participants": args.participants,
        "seeds": None if args.seeds is None else _seeds(args.seeds),
        "max_evaluations": args.maxfev,
        "fit": tuple(_fit(f) for f in args.fit) if args.fit else None,
    }
    base = load_study_config(args.study) if args.study else StudyConfig()
    given = {k: v for k, v in values.items() if v is not None}
    return SearchConfig(targets=targets, workers=args.workers, base=base, **given)


def search_command(args: argparse.Namespace, settings: SearchConfig) -> str:
    """The command that remakes the file, every setting spelled out (``--workers`` aside)."""
    words = ["shared-autonomy", "calibrate", "--out", args.out]
    for target in settings.targets:
        words += ["--target", str(target)]
    for metric, parameter in settings.levers_given:
        words += ["--fit", f"{metric}={parameter}"]
    words += ["--lh-step", str(settings.lh_step), "--participants", str(settings.participants)]
    words += ["--seeds", ",".join(map(str, settings.seeds))]
    words += ["--maxfev", str(settings.max_evaluations)]
    if args.study:
        words += ["--study", args.study]
    return shlex.join(words)


def run(args: argparse.Namespace) -> int:
    from shared_autonomy.calibration.fragment import check_replaceable

    if args.workers < 1:
        raise ConfigError(f"--workers {args.workers} must be at least 1")
    if args.from_db is not None:
        given = [f"--{f.replace('_', '-')}" for f in _SEARCH_FLAGS if getattr(args, f) is not None]
        if args.workers != 1:  # the fit of recorded people runs in this process
            given.append("--workers")
        if given:
            raise ConfigError(
                f"{given[0]} belongs to the search on target figures; --from-db fits the "
                "recorded people instead: give one of the two"
            )
        check_replaceable(args.out)
        return _from_db(args)
    if args.layout is not None:
        raise ConfigError(
            "--layout belongs to --from-db; a search on targets takes its layout from --study"
        )
    settings = settings_from_args(args)
    check_replaceable(args.out)
    return _search(args, settings)


def _search(args: argparse.Namespace, settings: SearchConfig) -> int:
    from shared_autonomy.calibration import (
        calibrate_to_targets,
        python_defaults,
        targets_header,
        write_fragment,
    )

    command = search_command(args, settings)
    print(
        f"calibrating {', '.join(settings.searched)} on "
        + ", ".join(map(str, settings.targets))
        + f" at LH step {settings.lh_step}: {settings.participants} participants x seeds "
        f"{','.join(map(str, settings.seeds))}, at most {settings.max_evaluations} evaluations"
    )
    try:
        if args.quiet:
            result = calibrate_to_targets(settings)
        else:
            result = _with_progress(settings, calibrate_to_targets)
    except KeyboardInterrupt:
        print(f"interrupted: nothing was written to {args.out}; a search starts anew when rerun")
        return 130
    write_fragment(args.out, targets_header(result, command), result.population)
    print(f"best of {len(result.evaluations)} evaluations ({result.message}):")
    for target, simulated, residual in zip(
        settings.targets, result.best.simulated, result.residuals, strict=True
    ):
        print(
            f"  {target.experiment} {target.metric}: target {target.value:.3f}, simulated "
            f"{simulated:.3f}, residual {residual:+.3f}"
        )
    print("PopulationConfig defaults (src/shared_autonomy/operators/population.py):")
    for line in python_defaults(result.population, settings.searched):
        print(f"    {line}")
    print(f"wrote {args.out}  (remake it: {command})")
    return 0


def _describe(settings: SearchConfig, point: Evaluation) -> str:
    from shared_autonomy.calibration.targets import searched_text

    moved = " ".join(f"{p} {searched_text(point.population, p)}" for p in settings.searched)
    figures = " ".join(
        f"{t.metric} {s:.3f}" for t, s in zip(settings.targets, point.simulated, strict=True)
    )
    return f"#{point.index}: {moved} -> {figures} (objective {point.objective:.2e})"


def _with_progress(settings: SearchConfig, search: Any) -> Any:
    from shared_autonomy.cli.bars import progress_bars

    bars = progress_bars()  # started once the workers are up: they fork before its thread
    task = bars.add_task("evaluations", total=settings.max_evaluations)

    def seen(point: Evaluation) -> None:
        bars.console.print(_describe(settings, point), highlight=False, soft_wrap=True)
        bars.update(task, completed=point.index)

    try:
        result = search(settings, seen, bars.start)
        bars.update(task, total=len(result.evaluations), completed=len(result.evaluations))
        return result
    finally:
        bars.stop()


def _from_db(args: argparse.Namespace) -> int:
    from shared_autonomy.calibration import calibrate_from_db, people_header, write_fragment

    words = ["shared-autonomy", "calibrate", "--from-db", args.from_db, "--out", args.out]
    if args.layout:
        words += ["--layout", args.layout]
    command = shlex.join(words)
    fit = calibrate_from_db(args.from_db, args.layout)
    header = people_header(fit, command)
    write_fragment(args.out, header, fit.population)
    for line in header[2:-1]:
        print(line)
    print(f"wrote {args.out}  (remake it: {command})")
    return 0
