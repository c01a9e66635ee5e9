"""The figure of a power analysis: power against participant count, the 0.8 line drawn.

Left, one line per hypothesis (the share of replicates whose verdict is *supported*); right,
the repeated-measures ANOVA of each metric at the first tested LH step, simulated (solid, with
its 95 % interval) beside the analytic power at the effect the simulation shows (dashed).
"""

from __future__ import annotations

from pathlib import Path

from matplotlib.axes import Axes
from matplotlib.figure import Figure

from shared_autonomy.analysis.metrics import METRIC_LABELS, METRICS
from shared_autonomy.files import replacing
from shared_autonomy.power.summary import PowerResult

TARGET = 0.8
"""The conventional power to plan for, drawn as a line."""


def write_power_figure(result: PowerResult, path: Path) -> Path:
    """Draw the figure into ``path`` (PNG)."""
    counts = [s.participants for s in result.settings]
    figure = Figure(figsize=(11, 4.2), layout="constrained")
    left, right = figure.subplots(1, 2, sharey=True)
    for hypothesis in result.config.hypotheses:
        _line(left, result, hypothesis, hypothesis)
    left.set_title(f"hypotheses ({result.config.replicates} replicates per count)")
    step = result.config.lh_steps[0]
    for index, metric in enumerate(METRICS):
        test = f"anova/{metric}/lh{step}"
        if test not in result.tests:
            continue
        color = f"C{index}"
        _line(right, result, test, METRIC_LABELS[metric], color)
        if test in result.effects:
            analytic = [s.analytic[test] for s in result.settings]
            right.plot(counts, analytic, "--", color=color)
    right.set_title(f"RM-ANOVA at LH step {step}: simulated (solid), analytic (dashed)")
    for axes in (left, right):
        axes.axhline(TARGET, color="0.4", linewidth=1, linestyle=":")
        axes.set_xlabel("participants")
        axes.set_xticks(counts)
        axes.set_ylim(-0.02, 1.02)
        axes.legend(fontsize=8, loc="best")
        axes.grid(alpha=0.3)
    left.set_ylabel("power (share of replicates significant)")
    with replacing(path) as partial:
        figure.savefig(partial, dpi=110, format="png", metadata={"Software": None})
    return path


def _line(axes: Axes, result: PowerResult, test: str, label: str, color: str | None = None) -> None:
    counts = [s.participants for s in result.settings]
    power = [s.power(test) for s in result.settings]
    low = [s.power(test) - s.ci(test)[0] for s in result.settings]
    high = [s.ci(test)[1] - s.power(test) for s in result.settings]
    axes.errorbar(counts, power, yerr=[low, high], marker="o", capsize=3, label=label, color=color)
