"""Reproduction of the paper: our verdicts on the 32 cells of Tables 4 and 5 beside the paper's.

A *cell* is one metric (§6.3) and one pair ``(EXP-k, EXP-5)``, ``k = 1..4``, at LH step 1
(Table 4) or 9 (Table 5): 4 × 4 × 2 = 32 cells. The paper's verdicts are
:data:`~shared_autonomy.analysis.reference.PAPER_VERDICTS`. Ours, from the computed statistics:

- ``S``: the repeated-measures ANOVA at that LH step is significant and the Holm-corrected
  post-hoc p < alpha with EXP-5 *better* (higher satisfaction or task return, fewer overrides,
  shorter episodes);
- ``S (EXP-5 worse)``: significant, with EXP-5 worse;
- ``NS``: anything else (the ANOVA or the pair not significant, or not testable);
- ``no data``: the study has no values for one of the two experiments at that LH step.

A cell *agrees* when both say ``S`` or neither does (the paper's ``NS`` and ``–`` are both
"not significant"; ``S (EXP-5 worse)`` is not an ``S``); a ``no data`` cell never agrees.

The hypotheses are judged by the paper's own criteria — how §7.2 reads Tables 4 and 5 into its
conclusions — applied to our verdicts (:func:`paper_criteria`). Applied to the paper's verdicts
they give the paper's conclusions (tested):

- **H1a** ("full support": "EXP-5 outperforms all other experiments at LH step 1"): *supported*
  when EXP-5 is ``S`` against each of EXP-1..4 on user satisfaction, user overrides and task
  return at LH step 1 (12 cells; episode length is left out, as the paper's EXP-1 and EXP-2
  were NS there and it still found full support); *partially supported* when some of the 12
  are; *not supported* when none is.
- **H1b** ("partial support … it depends on the interaction channels"): at LH step 9, for
  each EXP-k, SHFT did not hold long-horizon fine-tuning back when EXP-5 is still ``S`` against
  EXP-k on at least one metric and ``S (EXP-5 worse)`` on none. *Supported* when that holds
  for every EXP-k, *partially supported* for some (the paper: EXP-1 on task return, EXP-2 and
  EXP-3 on satisfaction; EXP-4 caught up), *not supported* for none.
- **H2** ("support": "long-horizon fine-tuning catches up in EXP-1 and EXP-4", "additional
  interaction channels after EXP-1 seem to contribute positively"): *supported* when at LH
  step 9 some metric separates the pairs — EXP-5 differs significantly (either way) from some
  EXP-k and not from others, so what long-horizon fine-tuning reached depends on the
  experiment's channels; *not supported* otherwise.

The results are frozen dataclasses; :func:`as_json` turns them into the ``reproduction`` entry
of ``stats.json`` (only the writer calls it).

>>> agrees("S", "S"), agrees("NS", "S (EXP-5 worse)"), agrees("S", "S (EXP-5 worse)")
(True, True, False)
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from shared_autonomy.analysis.config import pair_key
from shared_autonomy.analysis.formatting import format_mean, format_p, markdown
from shared_autonomy.analysis.metrics import HIGHER_IS_BETTER, METRIC_LABELS, METRICS
from shared_autonomy.analysis.reference import (
    PAPER_CONCLUSIONS,
    PAPER_EXPERIMENTS,
    PAPER_MEANS,
    PAPER_VERDICTS,
)
from shared_autonomy.analysis.results import MetricResult, StudyStats

REFERENCE = "EXP-5"
"""The experiment every pair of Tables 4 and 5 compares with."""

OTHERS: tuple[str, ...] = tuple(e for e in PAPER_EXPERIMENTS if e != REFERENCE)
"""EXP-1..EXP-4, in table order."""

LH_STEPS: dict[int, str] = {1: "first", 9: "last"}
"""The paper's LH steps and the keys of its reference figures (Table 4, Table 5)."""

H1A_METRICS: tuple[str, ...] = ("satisfaction", "override_rate", "task_return")
"""The metrics H1a is judged on (§7.2.1)."""

WORSE = f"S ({REFERENCE} worse)"
"""Our verdict on a cell significant with EXP-5 worse."""

Grid = Mapping[tuple[int, str, str], str]
"""Verdicts keyed ``(lh_step, metric, experiment)`` for the pair ``(experiment, EXP-5)``."""


def agrees(paper: str, ours: str) -> bool:
    """Whether two verdicts on a cell agree: both ``S``, or neither (``no data`` never)."""
    if ours == "no data":
        return False
    return (paper == "S") == (ours == "S")


@dataclass(frozen=True)
class CellVerdict:
    """One cell of Tables 4/5: the paper's verdict and means beside ours."""

    lh_step: int
    metric: str
    pair: str
    """``EXP-k vs EXP-5``."""
    paper: str
    """``S``, ``NS`` or ``–`` (no post-hoc test: the paper's ANOVA was not significant)."""
    ours: str
    """``S``, ``S (EXP-5 worse)``, ``NS`` or ``no data``."""
    agree: bool
    paper_means: tuple[float, float] | None
    """``(EXP-k, EXP-5)`` as the paper printed them (significant cells only), else None."""
    our_means: tuple[float | None, float | None]
    """``(EXP-k, EXP-5)`` over the participants in our test."""
    p_holm: float | None
    """Our Holm-corrected post-hoc p (None where no post-hoc test ran)."""


@dataclass(frozen=True)
class CriterionVerdict:
    """A hypothesis judged by the paper's own criterion (see the module docstring)."""

    name: str
    criterion: str
    verdict: str
    """``supported``, ``partially supported`` or ``not supported``."""
    paper: str
    """The paper's own verdict (§7.2)."""
    detail: Mapping[str, bool]
    """What the verdict rests on: per metric (H1a: EXP-5 ``S`` against all of EXP-1..4;
    H2: the metric separates the pairs at LH step 9) or per experiment (H1b)."""


@dataclass(frozen=True)
class Reproduction:
    """The 32 cells and the three hypotheses by the paper's criteria."""

    cells: tuple[CellVerdict, ...]
    hypotheses: Mapping[str, CriterionVerdict]
    notes: tuple[str, ...] = ()
    """Where our test differs from the paper's (threshold, Holm family, experiments)."""

    @property
    def agree(self) -> int:
        """Cells whose verdicts agree."""
        return sum(cell.agree for cell in self.cells)


@dataclass(frozen=True)
class ReproductionUnavailable:
    """Why the study cannot be set beside Tables 4 and 5."""

    reason: str


def reproduce(stats: StudyStats) -> Reproduction | ReproductionUnavailable:
    """The reproduction score of computed statistics (:func:`~.stats.compute_stats`)."""
    missing = [e for e in PAPER_EXPERIMENTS if e not in stats.experiments]
    if missing:
        return ReproductionUnavailable(
            f"the study lacks {', '.join(missing)}: Tables 4 and 5 compare EXP-1..EXP-4 with EXP-5"
        )
    if stats.reference != REFERENCE:
        return ReproductionUnavailable(
            f"the reference experiment is {stats.reference}, not {REFERENCE}: "
            "analyse with the reference EXP-5 to compare with Tables 4 and 5"
        )
    absent = [s for s in LH_STEPS if s not in stats.results]
    if absent:
        return ReproductionUnavailable(
            f"LH step(s) {', '.join(map(str, absent))} were not analysed: Tables 4 and 5 are LH "
            "steps 1 and 9 (analyse with lh_steps=(1, 9) on a study of 10 or more episodes)"
        )
    cells = {
        (step, metric, other): _cell(stats, step, metric, other)
        for step in LH_STEPS
        for metric in METRICS
        for other in OTHERS
    }
    grid = {key: cell.ours for key, cell in cells.items()}
    return Reproduction(tuple(cells.values()), paper_criteria(grid), _notes(stats))


def _cell(stats: StudyStats, step: int, metric: str, other: str) -> CellVerdict:
    entry = stats.results[step][metric]
    key = pair_key(other, REFERENCE)
    ours, p_holm = _our_verdict(entry, metric, other)
    paper = PAPER_VERDICTS[(LH_STEPS[step], metric)][other]
    means = entry.means
    return CellVerdict(
        lh_step=step,
        metric=metric,
        pair=key,
        paper=paper,
        ours=ours,
        agree=agrees(paper, ours),
        paper_means=PAPER_MEANS.get((LH_STEPS[step], metric), {}).get(other),
        our_means=(means.get(other), means.get(REFERENCE)),
        p_holm=p_holm,
    )


def _our_verdict(entry: MetricResult, metric: str, other: str) -> tuple[str, float | None]:
    if other not in entry.experiments or REFERENCE not in entry.experiments:
        return "no data", None
    test = entry.posthoc.get(pair_key(other, REFERENCE)) if entry.significant else None
    if test is None or not test.significant:
        return "NS", None if test is None else test.p_holm
    better = (test.mean_b > test.mean_a) == HIGHER_IS_BETTER[metric]
    return ("S" if better else WORSE), test.p_holm


def _notes(stats: StudyStats) -> tuple[str, ...]:
    settings = stats.settings
    notes = []
    if settings.alpha != 0.05:
        notes.append(f"significance at alpha = {settings.alpha}; the paper used 0.05")
    if settings.anova_gate != "p":
        notes.append("post-hoc tests gated on the Greenhouse–Geisser p; the paper's on p")
    if settings.pairs != "paper":
        notes.append("Holm correction across all pairs; the paper's across the four (EXP-k, EXP-5)")
    extra = [e for e in stats.experiments if e not in PAPER_EXPERIMENTS]
    if extra:
        notes.append(f"the ANOVAs include {', '.join(extra)} besides the paper's five")
    return tuple(notes)


# --------------------------------------------------------------------------- the criteria


def _graded(hits: int, total: int) -> str:
    if hits == total:
        return "supported"
    return "partially supported" if hits else "not supported"


def h1a(grid: Grid) -> CriterionVerdict:
    """H1a: EXP-5 ``S`` against each of EXP-1..4 on satisfaction, overrides, task return."""
    cells = [grid[(1, m, e)] == "S" for m in H1A_METRICS for e in OTHERS]
    detail = {m: all(grid[(1, m, e)] == "S" for e in OTHERS) for m in H1A_METRICS}
    return CriterionVerdict(
        "H1a",
        "EXP-5 significantly better than each of EXP-1..4 on user satisfaction, user overrides "
        "and task return at LH step 1 (12 cells)",
        _graded(sum(cells), len(cells)),
        PAPER_CONCLUSIONS["H1a"],
        detail,
    )


def h1b(grid: Grid) -> CriterionVerdict:
    """H1b: at LH step 9, EXP-5 still better than EXP-k somewhere and worse nowhere, per k."""
    detail = {
        e: any(grid[(9, m, e)] == "S" for m in METRICS)
        and not any(grid[(9, m, e)] == WORSE for m in METRICS)
        for e in OTHERS
    }
    return CriterionVerdict(
        "H1b",
        "at LH step 9, per EXP-k: EXP-5 still significantly better on at least one metric and "
        "significantly worse on none (supported for every EXP-k, partially for some)",
        _graded(sum(detail.values()), len(detail)),
        PAPER_CONCLUSIONS["H1b"],
        detail,
    )


def h2(grid: Grid) -> CriterionVerdict:
    """H2: at LH step 9 some metric separates the pairs (some significant, some not)."""
    significant = {m: [grid[(9, m, e)] in ("S", WORSE) for e in OTHERS] for m in METRICS}
    detail = {m: any(flags) and not all(flags) for m, flags in significant.items()}
    return CriterionVerdict(
        "H2",
        "at LH step 9, some metric on which EXP-5 differs significantly from some of EXP-1..4 "
        "and not from others: what long-horizon fine-tuning reached depends on the channels",
        "supported" if any(detail.values()) else "not supported",
        PAPER_CONCLUSIONS["H2"],
        detail,
    )


def paper_criteria(grid: Grid) -> dict[str, CriterionVerdict]:
    """H1a, H1b and H2 by the paper's criteria, from a grid of cell verdicts."""
    return {"H1a": h1a(grid), "H1b": h1b(grid), "H2": h2(grid)}


def paper_grid() -> dict[tuple[int, str, str], str]:
    """The paper's own verdicts as a :data:`Grid` (its criteria give its conclusions)."""
    return {
        (step, metric, other): PAPER_VERDICTS[(label, metric)][other]
        for step, label in LH_STEPS.items()
        for metric in METRICS
        for other in OTHERS
    }


# --------------------------------------------------------------------------- output


def as_json(result: Reproduction | ReproductionUnavailable) -> dict[str, Any]:
    """The ``reproduction`` entry of ``stats.json``."""
    if isinstance(result, ReproductionUnavailable):
        return {"available": False, "reason": result.reason}
    return {
        "available": True,
        "cells": len(result.cells),
        "agree": result.agree,
        "per_cell": [asdict(cell) for cell in result.cells],
        "hypotheses": {
            name: {**asdict(verdict), "detail": dict(verdict.detail)}
            for name, verdict in result.hypotheses.items()
        },
        "notes": list(result.notes),
    }


def _means_text(means: Sequence[float | None] | None, metric: str) -> str:
    if means is None:
        return ""
    return f"({format_mean(means[0], metric)}, {format_mean(means[1], metric)})"


def cell_table(result: Reproduction) -> pd.DataFrame:
    """The 32 cells, one row each: verdicts, agreement and means side by side."""
    rows = [
        {
            "LH step": cell.lh_step,
            "metric": METRIC_LABELS[cell.metric],
            "pair": cell.pair,
            "paper": cell.paper,
            "ours": cell.ours,
            "agree": "yes" if cell.agree else "no",
            "ours p_holm": format_p(cell.p_holm) if cell.p_holm is not None else "",
            "paper means": _means_text(cell.paper_means, cell.metric),
            "our means": _means_text(cell.our_means, cell.metric),
        }
        for cell in result.cells
    ]
    return pd.DataFrame(rows)


def hypothesis_table(result: Reproduction) -> pd.DataFrame:
    """H1a, H1b, H2: the paper's criterion, its verdict and ours by that criterion."""
    rows = [
        {
            "hypothesis": name,
            "criterion (paper §7.2)": verdict.criterion,
            "paper": verdict.paper,
            "ours": verdict.verdict,
            "on": ", ".join(k for k, v in verdict.detail.items() if v) or "none",
        }
        for name, verdict in result.hypotheses.items()
    ]
    return pd.DataFrame(rows)


def summary_line(result: Reproduction) -> str:
    """One sentence: how many of the cells agree."""
    return (
        f"{result.agree} of {len(result.cells)} cells of Tables 4 and 5 agree with the paper's "
        "verdicts (S: Holm-corrected p < 0.05 with EXP-5 better; NS or –: not significant)."
    )


def reproduction_markdown(result: Reproduction | ReproductionUnavailable) -> str:
    """The ``tables.md`` section."""
    head = "## Reproduction of the paper\n\n"
    if isinstance(result, ReproductionUnavailable):
        return f"{head}Not available: {result.reason}.\n"
    notes = "".join(f"\nNote: {n}.\n" for n in result.notes)
    return (
        f"{head}{summary_line(result)}\n{notes}\n{markdown(cell_table(result))}\n\n"
        f"Hypotheses by the paper's own criteria:\n\n{markdown(hypothesis_table(result))}\n"
    )


def write_reproduction_csv(result: Reproduction | ReproductionUnavailable, out: Path) -> list[Path]:
    """``reproduction.csv`` (the 32 cells) when the reproduction is available."""
    if isinstance(result, ReproductionUnavailable):
        return []
    path = out / "reproduction.csv"
    cell_table(result).to_csv(path, index=False)
    return [path]
