"""Tables 4 and 5 in the paper's layout, the ANOVA and reliability tables, as DataFrames.

Each function reads the typed statistics (:class:`~.results.StudyStats`) and returns a
DataFrame: the tidy long results (:func:`anova_frame`, :func:`posthoc_frame`,
:func:`interaction_frame`, one row per test) and the display tables of ``tables.md`` and the
report. A post-hoc cell reads as in the paper: the Holm-corrected p-value and the two means
``(mean_a, mean_b)``, ``NS`` where the pair is not significant, and ``-`` across a row whose
ANOVA is not significant (no post-hoc test was run). :func:`write_tables` writes them.

The number formats live in :mod:`~.formatting` and stay importable from here.

>>> format_p(0.0004), format_p(0.0123), format_p(None)
('< 0.001', '0.012', 'n/a')
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, fields
from pathlib import Path

import pandas as pd

from shared_autonomy.analysis.config import pair_key, pairs_for
from shared_autonomy.analysis.data import StudyData
from shared_autonomy.analysis.formatting import (
    format_mean,
    format_number,
    format_p,
    markdown,
    p_text,
)
from shared_autonomy.analysis.metrics import METRIC_LABELS, METRICS, PER_LENGTH_METRICS
from shared_autonomy.analysis.order import order_table
from shared_autonomy.analysis.reference import (
    PAPER_ANOVA_P,
    PAPER_CRONBACH_ALPHA,
    PAPER_EXPERIMENTS,
    PAPER_LH_STEPS,
    PAPER_MEANS,
)
from shared_autonomy.analysis.results import LikertResult, PairTest, StudyStats
from shared_autonomy.analysis.summary import likert_summary, metric_summary
from shared_autonomy.analysis.timing import decision_table
from shared_autonomy.analysis.workload import workload_table

__all__ = [
    "PER_LENGTH_NOTE",
    "alpha_table",
    "anova_frame",
    "anova_table",
    "cohen_table",
    "format_mean",
    "format_number",
    "format_p",
    "interaction_frame",
    "interaction_table",
    "likert_summary",
    "markdown",
    "metric_summary",
    "p_text",
    "paper_step_label",
    "per_length_metrics",
    "posthoc_frame",
    "posthoc_pairs",
    "posthoc_table",
    "reference_table",
    "write_tables",
]


def posthoc_pairs(stats: StudyStats) -> list[tuple[str, str]]:
    """The post-hoc pairs of the study in table order."""
    return pairs_for(stats.experiments, stats.reference, stats.settings.pairs)


def posthoc_table(
    stats: StudyStats, lh_step: int, metrics: Sequence[str] = METRICS
) -> pd.DataFrame:
    """Table 4/5 of one LH step: a row per metric, a column per pair."""
    rows = []
    for metric in metrics:
        entry = stats.results[lh_step][metric]
        row = {"metric": METRIC_LABELS[metric]}
        for a, b in posthoc_pairs(stats):
            key = pair_key(a, b)
            if not entry.significant:
                row[key] = "-" if entry.anova.testable else "not testable"
                continue
            test = entry.posthoc.get(key)
            if test is None:
                row[key] = "no data"
            elif not test.testable:
                row[key] = "not testable"
            elif not test.significant:
                row[key] = "NS"
            else:
                row[key] = (
                    f"{format_p(test.p_holm)} ({format_mean(test.mean_a, metric)}, "
                    f"{format_mean(test.mean_b, metric)})"
                )
        rows.append(row)
    return pd.DataFrame(rows)


def anova_table(stats: StudyStats, lh_step: int, metrics: Sequence[str] = METRICS) -> pd.DataFrame:
    """The repeated-measures ANOVA of every metric at one LH step."""
    alpha = stats.settings.alpha
    rows = []
    for metric in metrics:
        entry = stats.results[lh_step][metric]
        anova = entry.anova
        rows.append(
            {
                "metric": METRIC_LABELS[metric],
                "n": anova.n,
                "F": format_number(anova.F),
                "df": "n/a" if anova.df1 is None else f"{anova.df1}, {anova.df2}",
                "p": format_p(anova.p),
                "p (GG)": format_p(anova.p_gg),
                "result": (
                    anova.note
                    if not anova.testable
                    else "significant"
                    if entry.significant
                    else f"not significant at {alpha}"
                ),
            }
        )
    return pd.DataFrame(rows)


def interaction_table(stats: StudyStats) -> pd.DataFrame:
    """The experiment × LH-step interaction ANOVA of every metric."""
    rows = []
    for metric, entry in stats.interaction.items():
        rows.append(
            {
                "metric": METRIC_LABELS[metric],
                "n": entry.n,
                "F": format_number(entry.F),
                "df": f"{entry.df1}, {entry.df2}" if entry.testable else "n/a",
                "p": format_p(entry.p),
                "p (GG)": format_p(entry.p_gg),
                "note": entry.note,
            }
        )
    return pd.DataFrame(rows)


PER_LENGTH_NOTE = (
    "Satisfaction and overrides as paper §6.3 words them: per episode length, the person's own "
    "direct actions (which they cannot rate) counted in the denominator. Tables 4 and 5 above "
    "use them per autonomous action shown."
)


def per_length_metrics(stats: StudyStats) -> list[str]:
    """The paper's literal per-length rates the analysed results hold (none for a study
    without those columns)."""
    first = next(iter(stats.results.values()), {})
    return [m for m in PER_LENGTH_METRICS if m in first]


def paper_step_label(stats: StudyStats, lh_step: int) -> str | None:
    """``first`` (Table 4) or ``last`` (Table 5) when ``lh_step`` plays that role here."""
    steps = list(stats.results)
    if lh_step == PAPER_LH_STEPS["first"]:
        return "first"
    if len(steps) > 1 and lh_step == max(steps):
        return "last"
    return None


def reference_table(stats: StudyStats) -> pd.DataFrame:
    """Our means and ANOVA p beside the paper's (SPEC §9), for every cell the paper reports."""
    rows: list[dict[str, str]] = []
    if not set(PAPER_EXPERIMENTS) <= set(stats.experiments):
        return pd.DataFrame(rows, columns=["LH step", "metric", "comparison", "paper", "ours"])
    for step, metrics in stats.results.items():
        label = paper_step_label(stats, step)
        if label is None:
            continue
        # The last analysed step plays Table 5's role; the paper's figures are its LH 9.
        paper_step = PAPER_LH_STEPS[label]
        step_text = str(step) if step == paper_step else f"{step} (paper: {paper_step})"
        for metric in METRICS:
            entry = metrics[metric]
            paper_p = PAPER_ANOVA_P.get((label, metric))
            rows.append(
                {
                    "LH step": step_text,
                    "metric": METRIC_LABELS[metric],
                    "comparison": "ANOVA p",
                    "paper": format_p(paper_p),
                    "ours": format_p(entry.anova.p),
                }
            )
            for experiment, (mean_a, mean_b) in PAPER_MEANS.get((label, metric), {}).items():
                ours_a = entry.means.get(experiment)
                ours_b = entry.means.get("EXP-5")
                rows.append(
                    {
                        "LH step": step_text,
                        "metric": METRIC_LABELS[metric],
                        "comparison": f"means {experiment}, EXP-5",
                        "paper": f"({format_mean(mean_a, metric)}, {format_mean(mean_b, metric)})",
                        "ours": f"({format_mean(ours_a, metric)}, {format_mean(ours_b, metric)})",
                    }
                )
    return pd.DataFrame(rows, columns=["LH step", "metric", "comparison", "paper", "ours"])


def _likert(stats: StudyStats) -> LikertResult:
    if stats.likert is None:
        raise ValueError("the study has no questionnaire answers: no Likert table")
    return stats.likert


def alpha_table(stats: StudyStats) -> pd.DataFrame:
    """Cronbach's alpha per experiment with the reliability threshold and the paper's value."""
    likert = _likert(stats)
    rows = []
    for experiment, entry in likert.cronbach_alpha.items():
        ci = entry.ci95
        rows.append(
            {
                "experiment": experiment,
                "n": entry.n,
                "alpha": format_number(entry.alpha),
                "95% CI": f"[{ci[0]:.3f}, {ci[1]:.3f}]" if ci else "n/a",
                f"≥ {likert.threshold}": (
                    entry.note if not entry.testable else "yes" if entry.reliable else "no"
                ),
                "paper": format_number(PAPER_CRONBACH_ALPHA.get(experiment)),
            }
        )
    return pd.DataFrame(rows)


def cohen_table(stats: StudyStats) -> pd.DataFrame:
    """The Cohen's d matrix (row − column) on the Likert composite."""
    matrix = _likert(stats).cohen_d
    names = list(matrix)
    return pd.DataFrame(
        [
            {"d (row − column)": a, **{b: format_number(matrix[a][b], 2) for b in names}}
            for a in names
        ]
    )


def anova_frame(stats: StudyStats) -> pd.DataFrame:
    """One row per LH step and metric: the ANOVA, whether it is significant, who was left out."""
    rows = [
        {
            "lh_step": step,
            "metric": metric,
            **{k: getattr(entry.anova, k) for k in ("n", "F", "df1", "df2", "p", "p_gg", "eps")},
            "testable": entry.anova.testable,
            "significant": entry.significant,
            "excluded": " ".join(x.participant for x in entry.excluded),
            "note": entry.anova.note,
        }
        for step, metrics in stats.results.items()
        for metric, entry in metrics.items()
    ]
    return pd.DataFrame(rows, columns=ANOVA_COLUMNS)


ANOVA_COLUMNS = (
    "lh_step", "metric", "n", "F", "df1", "df2", "p", "p_gg", "eps", "testable", "significant",
    "excluded", "note",
)  # fmt: skip
"""The columns of ``anova.csv`` (written with its header when it has no rows)."""

POSTHOC_COLUMNS = ("lh_step", "metric", "pair", *(f.name for f in fields(PairTest)))
"""The columns of ``posthoc.csv``: a pair's key, then :class:`~.results.PairTest`'s fields
(written with the header when no ANOVA was significant, so the file still reads as a table)."""


def posthoc_frame(stats: StudyStats) -> pd.DataFrame:
    """One row per LH step, metric and pair tested: the fields of :class:`~.results.PairTest`."""
    rows = [
        {"lh_step": step, "metric": metric, "pair": key, **asdict(test)}
        for step, metrics in stats.results.items()
        for metric, entry in metrics.items()
        for key, test in entry.posthoc.items()
    ]
    return pd.DataFrame(rows, columns=POSTHOC_COLUMNS)


def interaction_frame(stats: StudyStats) -> pd.DataFrame:
    """One row per metric: the experiment × LH-step interaction (LH steps joined by spaces)."""
    rows = [
        {"metric": metric, **{k: v for k, v in asdict(entry).items() if k != "excluded"}}
        for metric, entry in stats.interaction.items()
    ]
    frame = pd.DataFrame(rows)
    frame["lh_steps"] = frame["lh_steps"].map(lambda s: " ".join(str(x) for x in s))
    return frame


def _step_title(stats: StudyStats, step: int) -> str:
    label = {"first": " (paper Table 4)", "last": " (paper Table 5)"}
    return f"## LH step {step}{label.get(paper_step_label(stats, step) or '', '')}"


def _objective_sections(stats: StudyStats) -> list[str]:
    sections = []
    for step in stats.results:
        sections.append(
            f"{_step_title(stats, step)}\n\nRepeated-measures ANOVA across experiments:\n\n"
            f"{markdown(anova_table(stats, step))}\n\n"
            f"Post-hoc paired t-tests, Holm-corrected: p-value (mean of the first, mean of the "
            f"second); NS: not significant; -: ANOVA not significant, no post-hoc test.\n\n"
            f"{markdown(posthoc_table(stats, step))}\n"
        )
    per_length = per_length_metrics(stats)
    if per_length:
        sections.append(
            "## The paper's literal rates, per episode length\n\n"
            + PER_LENGTH_NOTE
            + "\n\n"
            + "\n\n".join(
                f"LH step {s}:\n\n{markdown(anova_table(stats, s, per_length))}\n\n"
                f"{markdown(posthoc_table(stats, s, per_length))}"
                for s in stats.results
            )
            + "\n"
        )
    if stats.interaction:
        sections.append(
            "## Experiment × LH step interaction\n\n" + markdown(interaction_table(stats)) + "\n"
        )
    return sections


def _likert_section(stats: StudyStats) -> str:
    synthetic = " (synthetic answers)" if _likert(stats).synthetic else ""
    return (
        f"## Questionnaire{synthetic}\n\nCronbach's alpha per experiment:\n\n"
        f"{markdown(alpha_table(stats))}\n\nCohen's d on the Likert composite (row − column):\n\n"
        f"{markdown(cohen_table(stats))}\n"
    )


def _csv_frames(data: StudyData, stats: StudyStats) -> dict[str, pd.DataFrame]:
    """File name → frame of every CSV export, in the order they are written."""
    frames = {
        "anova.csv": anova_frame(stats),
        "posthoc.csv": posthoc_frame(stats),
        "metric_summary.csv": metric_summary(data),
    }
    if stats.interaction:
        frames["interaction.csv"] = interaction_frame(stats)
    for step in stats.results:
        frames[f"table_lh_step_{step}.csv"] = posthoc_table(stats, step)
    reference = reference_table(stats)
    if len(reference):
        frames["reference_comparison.csv"] = reference
    if stats.likert is not None:
        frames["cronbach_alpha.csv"] = alpha_table(stats)
        frames["likert_summary.csv"] = likert_summary(data)
    return frames


def write_tables(
    data: StudyData, stats: StudyStats, out_dir: Path, extra: Sequence[str] = ()
) -> list[Path]:
    """Write ``tables.md`` (with the Markdown sections ``extra`` at its end) and the CSV
    exports into ``out_dir``; return the paths written."""
    written: list[Path] = []
    for name, frame in _csv_frames(data, stats).items():
        frame.to_csv(out_dir / name, index=False)
        written.append(out_dir / name)
    sections = [f"# Analysis tables\n\nSource: `{stats.source or 'in-memory data'}`.\n"]
    sections += _objective_sections(stats)
    reference = reference_table(stats)
    if len(reference):
        sections.append("## Paper's figures beside ours\n\n" + markdown(reference) + "\n")
    if stats.likert is not None:
        matrix = pd.DataFrame(stats.likert.cohen_d).T
        matrix.index.name = "row"
        matrix.to_csv(out_dir / "cohen_d.csv")
        written.append(out_dir / "cohen_d.csv")
        sections.append(_likert_section(stats))
    optional = (  # real participants' extras and the order effects, where the study has them
        (
            decision_table(stats.decision_times) if stats.decision_times else None,
            "decision_times.csv",
            "## Decision times (real participants), s\n\nFrom a prompt shown to its answer; "
            "`plan_median_s` at the start of a plan.",
        ),
        (
            workload_table(stats.workload) if stats.workload else None,
            "workload.csv",
            "## Workload (raw NASA-TLX, real participants)\n\n0 very low .. 100 very high "
            "(performance: 0 perfect, 100 failure).",
        ),
        (
            order_table(stats.order_effects) if stats.order_effects else None,
            "order_effects.csv",
            "## Order effects\n\nThe participants ran the experiments in different orders: "
            "repeated-measures ANOVA with the experiment's position in each participant's order "
            "as the factor.",
        ),
    )
    for table, name, heading in optional:
        if table is not None:
            table.to_csv(out_dir / name, index=False)
            written.append(out_dir / name)
            sections.append(f"{heading}\n\n{markdown(table)}\n")
    path = out_dir / "tables.md"
    path.write_text("\n".join([*sections, *extra]), encoding="utf-8")
    written.append(path)
    return written
