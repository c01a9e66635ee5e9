"""The report's figures as PNG, drawn with matplotlib's Agg canvas (no display needed).

- ``<metric>_by_lh_step.png``: each §6.3 metric against the LH step, one line per experiment
  with its t-based 95 % confidence band over participants;
- ``shft_step.png`` (Figure 9): prior, likelihood and posterior over the actions of the
  study's first SHFT step;
- ``cohen_d.png`` (Figure 10): the Cohen's d matrix on the Likert composite, the reference's
  row framed red and each experiment against its predecessor framed blue;
- ``likert_items.png`` (Figure 11): each questionnaire item's answers per experiment, with
  mean (red), median (green) and standard deviation (black).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from shared_autonomy.analysis.data import ACTIONS, StudyData, natural_key
from shared_autonomy.analysis.metrics import METRIC_LABELS, METRICS
from shared_autonomy.analysis.reference import LIKERT_ITEMS
from shared_autonomy.analysis.results import StudyStats
from shared_autonomy.analysis.summary import metric_summary

DPI = 110
"""Resolution of the PNG files."""

ACTION_NAMES = ("L", "R", "F", "B")
"""Action labels 0..3 (Figure 9's axis)."""


def _save(figure: Figure, path: Path) -> Path:
    figure.savefig(path, dpi=DPI, metadata={"Software": None})
    return path


def metric_figure(
    summary: pd.DataFrame, metric: str, experiments: Sequence[str], marked: Sequence[int]
) -> Figure:
    """One metric against the LH step, a line and 95 % band per experiment."""
    figure = Figure(figsize=(6.4, 4.0), layout="constrained")
    axes = figure.add_subplot()
    rows = summary[summary["metric"] == metric]
    colours = [f"C{i}" for i in range(len(experiments))]
    for experiment, colour in zip(experiments, colours, strict=True):
        line = rows[rows["experiment"] == experiment].sort_values("lh_step")
        if line.empty:
            continue
        axes.plot(line["lh_step"], line["mean"], marker="o", ms=3, color=colour, label=experiment)
        axes.fill_between(
            line["lh_step"], line["ci_low"], line["ci_high"], color=colour, alpha=0.15, lw=0
        )
    for step in marked:
        axes.axvline(step, color="0.5", ls=":", lw=1)
    axes.set_xlabel("LH step (episode; 0 is the warm-up)")
    axes.set_ylabel(METRIC_LABELS[metric])
    axes.set_title(f"{METRIC_LABELS[metric]} over long-horizon fine-tuning (mean, 95 % CI)")
    axes.legend(fontsize="small", ncols=min(5, len(experiments)))
    axes.grid(alpha=0.3)
    return figure


def first_shft_step(steps: pd.DataFrame | None) -> pd.Series | None:
    """The first step record whose source is ``shft`` and which has every Figure-9 column."""
    if steps is None or steps.empty:
        return None
    needed = [f"{k}_{a}" for k in ("prior", "likelihood", "posterior") for a in range(ACTIONS)]
    if any(c not in steps.columns for c in needed):
        return None
    rows = steps[(steps["source"] == "shft") & steps[needed].notna().all(axis=1)]
    if rows.empty:
        return None
    return rows.iloc[0]


def shft_figure(row: pd.Series) -> Figure:
    """Figure 9: prior π0, likelihood p(g*|a, s) and posterior π_sh over the four actions."""
    figure = Figure(figsize=(8.0, 3.0), layout="constrained")
    panels = (
        ("prior", "prior π0(a|s)"),
        ("likelihood", "likelihood p(g*|a,s)"),
        ("posterior", "posterior π_sh(a|g*,s)"),
    )
    axes = figure.subplots(1, 3, sharey=True)
    for ax, (kind, title) in zip(axes, panels, strict=True):
        values = np.array([float(row[f"{kind}_{a}"]) for a in range(ACTIONS)])
        bars = ax.bar(ACTION_NAMES, values, color=["C0", "C1", "C2", "C3"])
        ax.bar_label(bars, labels=[f"{v:.3f}" for v in values], fontsize="small")
        ax.set_title(title, fontsize="medium")
        ax.set_ylim(0, 1.1)
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_ylabel("probability")
    goal = ""
    if "goal_r" in row.index and pd.notna(row["goal_r"]):
        goal = f", inferred goal g* = [{row['goal_r']:g}, {row['goal_theta']:g}]"
    figure.suptitle(
        f"SHFT step: participant {row['participant']}, {row['experiment']}, LH step "
        f"{row['lh_step']}, step {row['step']}, action {ACTION_NAMES[int(row['action'])]}{goal}",
        fontsize="medium",
    )
    return figure


def cohen_figure(
    matrix: Mapping[str, Mapping[str, float | None]], experiments: Sequence[str], reference: str
) -> Figure:
    """Figure 10: Cohen's d (row − column) on the Likert composite."""
    names = [e for e in experiments if e in matrix]
    values = np.array(
        [[np.nan if matrix[a][b] is None else matrix[a][b] for b in names] for a in names],
        dtype=float,
    )
    figure = Figure(figsize=(5.6, 4.8), layout="constrained")
    axes = figure.add_subplot()
    limit = max(1.0, float(np.nanmax(np.abs(values))) if np.isfinite(values).any() else 1.0)
    image = axes.imshow(values, cmap="RdBu_r", vmin=-limit, vmax=limit)
    figure.colorbar(image, ax=axes, label="Cohen's d")
    for i in range(len(names)):
        for j in range(len(names)):
            value = values[i, j]
            text = "n/a" if np.isnan(value) else f"{value:.2f}"
            colour = "white" if abs(value) > 0.6 * limit else "black"
            axes.text(j, i, text, ha="center", va="center", fontsize="small", color=colour)
    axes.set_xticks(range(len(names)), names)
    axes.set_yticks(range(len(names)), names)
    if reference in names:
        row = names.index(reference)
        axes.add_patch(Rectangle((-0.5, row - 0.5), len(names), 1, fill=False, ec="red", lw=2.5))
    for i in range(1, len(names)):
        axes.add_patch(Rectangle((i - 1.5, i - 0.5), 1, 1, fill=False, ec="blue", lw=1.5))
    axes.set_title("Cohen's d on the Likert composite (row − column)", fontsize="medium")
    return figure


def likert_figure(answers: pd.DataFrame, experiments: Sequence[str], synthetic: bool) -> Figure:
    """Figure 11: the answers to each item per experiment, with mean, median and SD."""
    items = sorted(set(answers["item"]), key=natural_key)
    names = [e for e in experiments if e in set(answers["experiment"])]
    columns = min(3, len(items))
    rows = -(-len(items) // columns)
    figure = Figure(figsize=(4.2 * columns, 3.4 * rows), layout="constrained")
    axes = np.atleast_1d(figure.subplots(rows, columns, squeeze=False).ravel())
    for ax, item in zip(axes, items, strict=False):
        scores = [  # an unanswered item is left out (a NaN blanked the whole box)
            answers[(answers["item"] == item) & (answers["experiment"] == e)]["score"]
            .dropna()
            .to_numpy(dtype=float)
            for e in names
        ]
        ax.boxplot(scores, tick_labels=names, widths=0.5, medianprops={"color": "green"})
        for k, values in enumerate(scores, start=1):
            if not len(values):
                continue
            mean, median = float(np.mean(values)), float(np.median(values))
            sd = float(np.std(values, ddof=1)) if len(values) > 1 else 0.0
            ax.text(k + 0.3, mean, f"{mean:.1f}", color="red", fontsize="x-small", va="center")
            ax.text(k - 0.45, median, f"{median:g}", color="green", fontsize="x-small")
            ax.text(k, 0.2, f"sd {sd:.2f}", color="black", fontsize="x-small", ha="center")
        label = LIKERT_ITEMS.get(item, "")
        ax.set_title(
            f"item {item}: {label}" if label else f"item {item}", fontsize="small", wrap=True
        )
        ax.set_ylim(0, 7.6)
        ax.set_yticks(range(1, 8))
        ax.tick_params(axis="x", labelsize="x-small")
        ax.grid(axis="y", alpha=0.3)
    for ax in axes[len(items) :]:
        ax.set_visible(False)
    marker = " (synthetic answers)" if synthetic else ""
    figure.suptitle(
        f"Questionnaire answers per experiment{marker}: mean red, median green, SD black",
        fontsize="medium",
    )
    return figure


def write_figures(
    data: StudyData, stats: StudyStats, out_dir: Path
) -> tuple[list[Path], list[str]]:
    """Draw every figure the data allow into ``out_dir``; return the paths and skip notes."""
    written: list[Path] = []
    notes: list[str] = []
    summary = metric_summary(data)
    marked = list(stats.results)
    for metric in METRICS:
        figure = metric_figure(summary, metric, data.experiments, marked)
        written.append(_save(figure, out_dir / f"{metric}_by_lh_step.png"))
    row = first_shft_step(data.steps)
    if row is None:
        notes.append(
            "Figure 9 skipped: the study has no step record with source 'shft' and its "
            "prior/likelihood/posterior columns"
            + (" (no steps were given)" if data.steps is None else "")
        )
    else:
        written.append(_save(shft_figure(row), out_dir / "shft_step.png"))
    likert = stats.likert
    if likert is None:
        notes.append("Figures 10 and 11 skipped: no questionnaire answers")
    else:
        figure = cohen_figure(likert.cohen_d, data.experiments, data.reference)
        written.append(_save(figure, out_dir / "cohen_d.png"))
        figure = likert_figure(data.questionnaire, data.experiments, likert.synthetic)
        written.append(_save(figure, out_dir / "likert_items.png"))
    return written, notes
