"""``shared-autonomy analyze``: the paper's statistics, tables, figures and report of a study."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from shared_autonomy.errors import ConfigError


def _lh_steps(text: str) -> tuple[int, ...]:
    try:
        steps = tuple(int(part) for part in text.split(",") if part.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--lh-steps {text!r} must be comma-separated integers, e.g. 1,9"
        ) from None
    if not steps or min(steps) < 0:
        raise argparse.ArgumentTypeError(
            f"--lh-steps {text!r} must name at least one LH step ≥ 0, e.g. 1,9"
        )
    if len(set(steps)) < len(steps):
        raise argparse.ArgumentTypeError(
            f"--lh-steps {text!r} names an LH step twice: give each once, e.g. 1,9"
        )
    return steps  # AnalysisConfig keeps them in ascending order


def add_parser(commands: Any) -> None:
    parser = commands.add_parser(
        "analyze",
        help="statistics, tables, figures and an HTML report of a study (paper §6.3, §7)",
        description=(
            "Analyse a study as the paper does (§6.3, §7.2–7.3): per chosen LH step and metric "
            "a repeated-measures ANOVA across experiments, Holm-corrected post-hoc paired "
            "t-tests against the reference experiment (Tables 4, 5), Cronbach's alpha and "
            "Cohen's d on the questionnaire (Figure 10), the figures, and one self-contained "
            "report.html. INPUT is a CSV of episode metrics (columns participant, experiment, "
            "lh_step, satisfaction, override_rate, task_return, episode_length), a directory "
            "written by `shared-autonomy export`, or a study database path or URL."
        ),
    )
    parser.add_argument("input", metavar="INPUT", help="episode CSV, export directory or database")
    parser.add_argument("--out", required=True, type=Path, metavar="DIR", help="output directory")
    parser.add_argument(
        "--lh-steps",
        type=_lh_steps,
        default=None,
        metavar="K,L",
        help="LH steps to compare the experiments at (default 1,9: Tables 4 and 5)",
    )
    parser.add_argument(
        "--pairs",
        choices=("paper", "all"),
        default="paper",
        help="post-hoc pairs: each experiment vs the reference (paper) or all pairs",
    )
    parser.add_argument(
        "--questionnaire",
        type=Path,
        metavar="CSV",
        help="questionnaire answers (participant, experiment, item, score[, synthetic])",
    )
    parser.add_argument(
        "--reference",
        metavar="EXP",
        help="experiment compared with all others (default: the last without an :arbitration "
        "suffix)",
    )
    parser.add_argument(
        "--kind",
        choices=("human", "simulated"),
        help=(
            "analyse only the real people (human, recorded through `serve`) or only the "
            "simulated participants of a study that has both (default: everyone)"
        ),
    )
    parser.add_argument(
        "--alpha", type=float, default=0.05, help="significance threshold (default 0.05)"
    )
    parser.add_argument(
        "--gate",
        choices=("p", "p_gg"),
        default="p",
        help="ANOVA p that decides whether post-hoc tests run: uncorrected (paper) or GG",
    )
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from shared_autonomy.analysis import AnalysisConfig, analyze, load_study
    from shared_autonomy.analysis.stats import episode_participants

    if not 0.0 < args.alpha < 1.0:
        raise ConfigError(f"--alpha {args.alpha} must lie in (0, 1), e.g. 0.05")
    data = load_study(args.input, args.questionnaire, args.kind)
    if args.reference:
        data = data.with_reference(args.reference)
    present = data.lh_steps
    if args.lh_steps is not None and not set(args.lh_steps) & set(present):
        raise ConfigError(  # named by the user: an empty analysis would answer nothing
            f"--lh-steps {','.join(map(str, args.lh_steps))}: the study has none of them (its "
            f"LH steps are {', '.join(map(str, present))}): pick from these"
        )
    settings = AnalysisConfig(
        lh_steps=args.lh_steps or (1, 9), pairs=args.pairs, alpha=args.alpha, anova_gate=args.gate
    )
    analysis = analyze(data, args.out, settings=settings)
    stats = analysis.stats
    played = episode_participants(data)
    answers_only = len(stats.participants) - len(played)
    print(
        f"analysed {len(played)} participants × {len(stats.experiments)} "
        f"experiments at LH steps {', '.join(str(s) for s in stats.lh_steps)}"
        + (f" (and {answers_only} with questionnaire answers only)" if answers_only else "")
    )
    for name, entry in analysis.hypotheses.items():
        print(f"  {name}: {entry.verdict}")
    for message in stats.messages:
        print(f"  note: {message}")
    print(f"report: {(args.out / 'report.html').resolve()}")
    return 0
