"""The default study against the paper: its figures and targets on study seeds 0, 1, 2 (issue 13).

Runs the default study (``run_study(StudyConfig(seed=s))``: 10 simulated participants ×
EXP-1..EXP-5 × 10 episodes on the `paper` layout) for each study seed into a temporary
folder, analyses each (``analyze(load_study(db), out)``) and prints, beside the paper's
figures: EXP-1 and EXP-5 satisfaction and override rate at LH step 1 (mean of seeds and per
seed), each experiment's satisfaction rise from LH step 1 to 9, Cronbach's α per experiment,
the cells of Tables 4/5 whose verdicts agree with the paper's (per seed, and on the median
seed), H1a by the paper's criteria per seed, the wall time, and the issue's targets, met or not.
``--quick`` runs seed 0 only. The figures are measured, not judged: the simulated operators
and the base policy decide them.

Targets: calibrated — EXP-1 at LH step 1, satisfaction 0.423 ± 0.05 and override rate
0.073 ± 0.02 (mean of seeds); held out — EXP-5 at LH step 1, satisfaction 0.778 ± 0.10 and
override rate ≤ 0.03 (mean of seeds), ≥ 26 of 32 cells agree on the median seed, H1a on
satisfaction on every seed, each of EXP-1..4 rises ≥ +0.10 from LH step 1 to 9 (mean of
seeds), α ≥ 0.7 in every experiment on every seed; the study with its analysis ≤ 60 s (the
slowest seed, at ``--workers``; the target is for 2 cores).

``--json`` prints one object on the last line (null where a figure is undefined):

- ``seeds``, ``workers``;
- ``lh1``: ``{"EXP-1" | "EXP-5": {"satisfaction" | "override_rate": {"paper", "mean",
  "per_seed"}}}`` — the experiment's mean over participants at LH step 1;
- ``rise_lh1_to_lh9``: ``{experiment: {"paper", "mean", "per_seed"}}`` — satisfaction at LH
  step 9 minus at LH step 1 (``paper`` where both of its means are printed);
- ``cronbach_alpha``: ``{experiment: {"paper", "min", "per_seed"}}``;
- ``cells_agree``: ``{"of": 32, "per_seed", "median_seed"}``;
- ``h1a``: ``{"paper", "per_seed", "satisfaction_per_seed"}`` — the verdict by the paper's
  criteria, and whether EXP-5 is significantly better than each of EXP-1..4 on satisfaction;
- ``wall_s``: ``{"study_per_seed", "analysis_per_seed", "max_total"}``;
- ``targets``: ``{name: {"target", "value", "met"}}``.

``--study FILE`` runs the same figures with a study file's settings instead of the defaults
(what the README's table of ``target_kl`` settings was measured with).

    python bench/reproduction.py [--quick] [--json] [--workers N] [--study FILE]
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from shared_autonomy.analysis import Analysis, StudyStats, analyze, load_study
from shared_autonomy.analysis.reference import (
    PAPER_CONCLUSIONS,
    PAPER_CRONBACH_ALPHA,
    PAPER_EXPERIMENTS,
    PAPER_MEANS,
)
from shared_autonomy.analysis.reproduction import Reproduction
from shared_autonomy.errors import ConfigError
from shared_autonomy.study import StudyConfig, run_study
from shared_autonomy.study.config import load_study_config

SEEDS = (0, 1, 2)
SHOWN = ("EXP-1", "EXP-5")
"""Experiments whose LH-step-1 rates are compared with the paper's."""
RATES = ("satisfaction", "override_rate")
WALL_TARGET_S = 60.0


@dataclass(frozen=True)
class SeedFigures:
    """What one study seed gives (None where the analysis could not compute it)."""

    seed: int
    lh1: Mapping[str, Mapping[str, float | None]]
    """Experiment → metric → mean at LH step 1."""
    rise: Mapping[str, float | None]
    alpha: Mapping[str, float | None]
    agree: int | None
    h1a: str | None
    h1a_satisfaction: bool | None
    study_s: float
    analysis_s: float


def _mean(stats: StudyStats, step: int, metric: str, experiment: str) -> float | None:
    entry = stats.results.get(step, {}).get(metric)
    return None if entry is None else entry.means.get(experiment)


def _difference(a: float | None, b: float | None) -> float | None:
    return None if a is None or b is None else b - a


def figures_of(seed: int, analysis: Analysis, study_s: float, analysis_s: float) -> SeedFigures:
    """The benchmark's figures from one study's analysis (what its ``stats.json`` holds)."""
    stats = analysis.stats
    rise = {
        e: _difference(_mean(stats, 1, "satisfaction", e), _mean(stats, 9, "satisfaction", e))
        for e in PAPER_EXPERIMENTS
    }
    alphas = {} if stats.likert is None else stats.likert.cronbach_alpha
    alpha = {e: alphas[e].alpha if e in alphas else None for e in PAPER_EXPERIMENTS}
    reproduction = analysis.reproduction
    h1a = reproduction.hypotheses["H1a"] if isinstance(reproduction, Reproduction) else None
    return SeedFigures(
        seed=seed,
        lh1={e: {m: _mean(stats, 1, m, e) for m in RATES} for e in SHOWN},
        rise=rise,
        alpha=alpha,
        agree=reproduction.agree if isinstance(reproduction, Reproduction) else None,
        h1a=None if h1a is None else h1a.verdict,
        h1a_satisfaction=None if h1a is None else bool(h1a.detail["satisfaction"]),
        study_s=study_s,
        analysis_s=analysis_s,
    )


def one_seed(seed: int, workers: int, folder: Path, base: StudyConfig | None = None) -> SeedFigures:
    """The figures of the study ``base`` (default: the default study) on study seed ``seed``."""
    db = folder / f"study-seed{seed}.sqlite"
    start = time.perf_counter()
    config = StudyConfig() if base is None else base
    run_study(config.with_overrides(seed=seed), db, workers=workers)
    studied = time.perf_counter()
    analysis = analyze(load_study(str(db)), folder / f"analysis-seed{seed}")
    return figures_of(seed, analysis, studied - start, time.perf_counter() - studied)


# --------------------------------------------------------------------------- aggregates


def min_or_none(values: Sequence[float | None]) -> float | None:
    """Smallest over the seeds (or experiments); None when any lacks the figure."""
    return None if any(v is None for v in values) else min(v for v in values if v is not None)


def mean_of(values: Sequence[float | None]) -> float | None:
    """Mean over the seeds; None when any seed lacks the figure."""
    if not values or any(v is None for v in values):
        return None
    return statistics.fmean(v for v in values if v is not None)


def paper_lh1(experiment: str, metric: str) -> float:
    means = PAPER_MEANS[("first", metric)]
    return means["EXP-1"][1] if experiment == "EXP-5" else means[experiment][0]


def paper_rise(experiment: str) -> float | None:
    """LH 9 minus LH 1 satisfaction where the paper printed both means (Tables 4 and 5)."""
    first, last = PAPER_MEANS[("first", "satisfaction")], PAPER_MEANS[("last", "satisfaction")]
    if experiment == "EXP-5":
        return next(iter(last.values()))[1] - next(iter(first.values()))[1]
    if experiment in first and experiment in last:
        return last[experiment][0] - first[experiment][0]
    return None


def median_seed_agree(runs: Sequence[SeedFigures]) -> int | None:
    counts = [r.agree for r in runs]
    if any(c is None for c in counts):
        return None
    return int(statistics.median_low(c for c in counts if c is not None))


def summary(runs: Sequence[SeedFigures], workers: int) -> dict[str, Any]:
    """Every figure of the benchmark as the JSON object ``--json`` prints (without targets)."""
    return {
        "seeds": [r.seed for r in runs],
        "workers": workers,
        "lh1": {
            e: {
                m: {
                    "paper": paper_lh1(e, m),
                    "mean": mean_of([r.lh1[e][m] for r in runs]),
                    "per_seed": [r.lh1[e][m] for r in runs],
                }
                for m in RATES
            }
            for e in SHOWN
        },
        "rise_lh1_to_lh9": {
            e: {
                "paper": paper_rise(e),
                "mean": mean_of([r.rise[e] for r in runs]),
                "per_seed": [r.rise[e] for r in runs],
            }
            for e in PAPER_EXPERIMENTS
        },
        "cronbach_alpha": {
            e: {
                "paper": PAPER_CRONBACH_ALPHA[e],
                "min": min_or_none([r.alpha[e] for r in runs]),
                "per_seed": [r.alpha[e] for r in runs],
            }
            for e in PAPER_EXPERIMENTS
        },
        "cells_agree": {
            "of": 32,
            "per_seed": [r.agree for r in runs],
            "median_seed": median_seed_agree(runs),
        },
        "h1a": {
            "paper": PAPER_CONCLUSIONS["H1a"],
            "per_seed": [r.h1a for r in runs],
            "satisfaction_per_seed": [r.h1a_satisfaction for r in runs],
        },
        "wall_s": {
            "study_per_seed": [r.study_s for r in runs],
            "analysis_per_seed": [r.analysis_s for r in runs],
            "max_total": max(r.study_s + r.analysis_s for r in runs),
        },
    }


# --------------------------------------------------------------------------- targets


def _within(value: float | None, centre: float, tolerance: float) -> bool:
    return value is not None and abs(value - centre) <= tolerance


def _at_most(value: float | None, bound: float) -> bool:
    return value is not None and value <= bound


def _at_least(value: float | None, bound: float) -> bool:
    return value is not None and value >= bound


Target = tuple[str, str, Callable[[dict[str, Any]], Any], Callable[[Any], bool]]
"""Name, what is asked, the figure it reads, and whether the figure meets it."""

TARGETS: tuple[Target, ...] = (
    (
        "exp1_lh1_satisfaction",
        "calibrated: EXP-1 LH 1 satisfaction 0.423 ± 0.05 (mean of seeds)",
        lambda f: f["lh1"]["EXP-1"]["satisfaction"]["mean"],
        lambda v: _within(v, 0.423, 0.05),
    ),
    (
        "exp1_lh1_override_rate",
        "calibrated: EXP-1 LH 1 override rate 0.073 ± 0.02 (mean of seeds)",
        lambda f: f["lh1"]["EXP-1"]["override_rate"]["mean"],
        lambda v: _within(v, 0.073, 0.02),
    ),
    (
        "exp5_lh1_satisfaction",
        "held out: EXP-5 LH 1 satisfaction 0.778 ± 0.10 (mean of seeds)",
        lambda f: f["lh1"]["EXP-5"]["satisfaction"]["mean"],
        lambda v: _within(v, 0.778, 0.10),
    ),
    (
        "exp5_lh1_override_rate",
        "held out: EXP-5 LH 1 override rate ≤ 0.03 (mean of seeds)",
        lambda f: f["lh1"]["EXP-5"]["override_rate"]["mean"],
        lambda v: _at_most(v, 0.03),
    ),
    (
        "cells_agree_median_seed",
        "held out: ≥ 26 of 32 cells agree on the median seed",
        lambda f: f["cells_agree"]["median_seed"],
        lambda v: _at_least(v, 26),
    ),
    (
        "h1a_satisfaction_every_seed",
        "held out: H1a on satisfaction on every seed",
        lambda f: f["h1a"]["satisfaction_per_seed"],
        lambda v: all(x is True for x in v),
    ),
    (
        "rise_exp1_to_exp4",
        "held out: each of EXP-1..4 rises ≥ +0.10 from LH 1 to 9 (mean of seeds)",
        lambda f: min_or_none([f["rise_lh1_to_lh9"][e]["mean"] for e in PAPER_EXPERIMENTS[:4]]),
        lambda v: _at_least(v, 0.10),
    ),
    (
        "alpha_every_experiment",
        "held out: Cronbach's α ≥ 0.7 in every experiment (every seed)",
        lambda f: min_or_none([f["cronbach_alpha"][e]["min"] for e in PAPER_EXPERIMENTS]),
        lambda v: _at_least(v, 0.7),
    ),
    (
        "wall_time",
        f"study + analysis ≤ {WALL_TARGET_S:.0f} s (slowest seed; the target is for 2 cores)",
        lambda f: f["wall_s"]["max_total"],
        lambda v: _at_most(v, WALL_TARGET_S),
    ),
)


def judge(figures: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """Each target with the figure it reads and whether it is met."""
    out = {}
    for name, text, read, met in TARGETS:
        value = read(figures)
        out[name] = {"target": text, "value": value, "met": bool(met(value))}
    return out


# --------------------------------------------------------------------------- printing


SHORT_VERDICTS = {"supported": "yes", "partially supported": "partial", "not supported": "no"}
"""Hypothesis verdicts as the table prints them."""


def _text(value: Any, signed: bool = False) -> str:
    if value is None:
        return "—"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, list):
        return ", ".join(_text(v) for v in value)
    if isinstance(value, str):
        return SHORT_VERDICTS.get(value, value)
    if isinstance(value, float):
        return f"{value:+.3f}" if signed else f"{value:.3f}"
    return str(value)


def _row(
    label: str, paper: Any, overall: Any, per_seed: Sequence[Any], signed: bool = False
) -> str:
    values = [paper, overall, *per_seed]
    return f"{label:<38}" + "".join(f"{_text(v, signed):>11}" for v in values)


def print_table(figures: dict[str, Any], targets: Mapping[str, Mapping[str, Any]]) -> None:
    seeds = figures["seeds"]
    print(
        f"the default study beside the paper, study seed(s) {', '.join(map(str, seeds))} "
        f"(--workers {figures['workers']})"
    )
    print(
        f"{'figure':<38}{'paper':>11}{'all seeds':>11}"
        + "".join(f"{f'seed {s}':>11}" for s in seeds)
    )
    for e, rates in figures["lh1"].items():
        for m, f in rates.items():
            print(_row(f"{e} {m}, LH step 1 (mean)", f["paper"], f["mean"], f["per_seed"]))
    for e, f in figures["rise_lh1_to_lh9"].items():
        print(_row(f"{e} satisfaction, LH 9 − LH 1", f["paper"], f["mean"], f["per_seed"], True))
    for e, f in figures["cronbach_alpha"].items():
        print(_row(f"{e} Cronbach's α (all: min)", f["paper"], f["min"], f["per_seed"]))
    cells = figures["cells_agree"]
    print(_row("cells agreeing of 32 (all: median)", None, cells["median_seed"], cells["per_seed"]))
    h1a = figures["h1a"]
    print(_row("H1a by the paper's criteria", h1a["paper"], None, h1a["per_seed"]))
    print(_row("H1a on satisfaction", True, None, h1a["satisfaction_per_seed"]))
    wall = figures["wall_s"]
    totals = [a + b for a, b in zip(wall["study_per_seed"], wall["analysis_per_seed"], strict=True)]
    print(_row("study + analysis, s (all: max)", None, wall["max_total"], totals))
    print("targets:")
    for target in targets.values():
        verdict = "met" if target["met"] else "NOT met"
        print(f"  {verdict:<8} {target['target']}: {_text(target['value'])}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="study seed 0 only")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON last")
    parser.add_argument("--workers", type=int, default=2, help="runs at once (default 2)")
    parser.add_argument(
        "--study",
        metavar="FILE",
        help="a study file whose settings replace the defaults (e.g. [sppo] target_kl = 0.02), "
        "to see what a setting does to the figures; its seed is replaced by each study seed",
    )
    args = parser.parse_args()
    if args.workers < 1:
        parser.error(f"--workers {args.workers} must be at least 1")
    try:
        base = None if args.study is None else load_study_config(args.study)
    except ConfigError as error:
        parser.error(str(error))
    seeds = SEEDS[:1] if args.quick else SEEDS
    if args.study is not None:
        print(f"settings: {args.study} (the targets are judged all the same)")
    with tempfile.TemporaryDirectory() as tmp:
        runs = [one_seed(seed, args.workers, Path(tmp), base) for seed in seeds]
    figures = summary(runs, args.workers)
    targets = judge(figures)
    print_table(figures, targets)
    if args.json:
        print(json.dumps(rounded({**figures, "targets": targets})))


def rounded(value: Any) -> Any:
    """``value`` with every float rounded to 4 decimals (for the JSON line)."""
    if isinstance(value, dict):
        return {k: rounded(v) for k, v in value.items()}
    if isinstance(value, list):
        return [rounded(v) for v in value]
    return round(value, 4) if isinstance(value, float) else value


if __name__ == "__main__":
    main()
