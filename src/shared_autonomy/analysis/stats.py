"""The statistics of paper §6.3 and §7.2–7.3 of one study: :func:`compute_stats`.

Per chosen LH step and metric: a repeated-measures ANOVA with the experiment as the
within-subject factor, then — when the ANOVA is significant — paired t-tests for the pairs
``(EXP-k, reference)`` or all pairs, Holm-corrected across those pairs (:mod:`~.anova`). On
the questionnaire: Cronbach's alpha per experiment and Cohen's d between every two
experiments on the Likert composite (:mod:`~.likert`). Beyond the paper, the experiment ×
LH-step interaction over the chosen LH steps, which asks H2 directly.

Participants missing a cell are left out of that test with a message; a constant metric or a
pair without variance is reported as not testable instead of failing. The result is a
:class:`~.results.StudyStats` record; :mod:`~.stats_json` writes it as ``stats.json``.

The settings, the metrics' names and the single tests live in their own modules and stay
importable from here.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import pandas as pd

from shared_autonomy.analysis.anova import interaction_anova, posthoc, rm_anova
from shared_autonomy.analysis.config import AnalysisConfig, pair_key, pairs_for
from shared_autonomy.analysis.data import StudyData, natural_key
from shared_autonomy.analysis.likert import cohen_d, cronbach_alpha, likert_stats
from shared_autonomy.analysis.metrics import HIGHER_IS_BETTER, METRIC_LABELS, METRICS
from shared_autonomy.analysis.numeric import complete_cases, finite, pingouin
from shared_autonomy.analysis.order import order_effects
from shared_autonomy.analysis.results import InteractionResult, MetricResult, StudyStats
from shared_autonomy.analysis.timing import decision_times
from shared_autonomy.analysis.workload import workload_summary

__all__ = [
    "HIGHER_IS_BETTER",
    "METRIC_LABELS",
    "AnalysisConfig",
    "cell_table",
    "cohen_d",
    "complete_cases",
    "compute_stats",
    "cronbach_alpha",
    "episode_participants",
    "interaction_anova",
    "likert_stats",
    "metric_stats",
    "pair_key",
    "pairs_for",
    "pingouin",
    "posthoc",
    "rm_anova",
]


def cell_table(
    episodes: pd.DataFrame, lh_step: int, metric: str, experiments: Sequence[str]
) -> pd.DataFrame:
    """Participants × experiments values of one metric at one LH step (NaN where missing)."""
    rows = episodes[episodes["lh_step"] == lh_step]
    wide = rows.pivot(index="participant", columns="experiment", values=metric)
    wide = wide.reindex(columns=list(experiments))
    return wide.reindex(sorted(wide.index, key=natural_key))


def episode_participants(data: StudyData) -> list[str]:
    """Participants with at least one episode, in natural order."""
    ids = set(data.episodes["participant"].unique())
    return [p for p in data.participants if p in ids]


def metric_stats(
    data: StudyData, lh_step: int, metric: str, settings: AnalysisConfig, messages: list[str]
) -> MetricResult:
    """ANOVA and post-hoc tests of one metric at one LH step (one row of Table 4 or 5)."""
    wide = cell_table(data.episodes, lh_step, metric, data.experiments)
    where = f"LH step {lh_step}, {metric}"
    tested = [e for e in data.experiments if bool(wide[e].notna().any())]
    absent = [e for e in data.experiments if e not in tested]
    if absent:
        messages.append(
            f"{where}: no values for {', '.join(absent)}: left out of this test, which compares "
            f"{', '.join(tested) or 'nothing'}"
        )
    complete, excluded = complete_cases(wide[tested], episode_participants(data))
    for left_out in excluded:
        messages.append(
            f"{where}: participant {left_out.participant} left out (no value for "
            f"{', '.join(left_out.missing)}); testing the other {len(complete)}"
        )
    anova = rm_anova(complete)
    if not anova.testable:
        messages.append(f"{where}: not testable, {anova.note}")
    gate = anova.p_gg if settings.anova_gate == "p_gg" else anova.p
    significant = bool(anova.testable and gate is not None and gate < settings.alpha)
    pairs = [
        (a, b)
        for a, b in pairs_for(data.experiments, data.reference, settings.pairs)
        if a in tested and b in tested
    ]
    return MetricResult(
        n=len(complete),
        participants=tuple(str(p) for p in complete.index),
        experiments=tuple(tested),
        excluded=excluded,
        means={
            e: finite(complete[e].mean()) if e in tested and len(complete) else None
            for e in data.experiments
        },
        anova=anova,
        significant=significant,
        posthoc=posthoc(complete, pairs, settings.alpha) if significant else {},
    )


def _interaction_stats(
    data: StudyData,
    steps: Sequence[int],
    results: Mapping[int, Mapping[str, MetricResult]],
    messages: list[str],
) -> dict[str, InteractionResult]:
    interaction: dict[str, InteractionResult] = {}
    if len(steps) < 2:
        return interaction
    for metric in METRICS:
        # Experiments without any value at one of the steps were left out there already.
        shared = [
            e
            for e in data.experiments
            if all(e in results[step][metric].experiments for step in steps)
        ]
        entry = interaction_anova(data.episodes, metric, steps, shared, episode_participants(data))
        where = f"experiment × LH step interaction of {metric}"
        if entry.excluded:
            who = ", ".join(x.participant for x in entry.excluded)
            messages.append(
                f"{where}: participant(s) {who} left out (missing cells); testing the other "
                f"{entry.n}"
            )
        if not entry.testable:
            messages.append(f"{where}: not testable, {entry.note}")
        interaction[metric] = entry
    return interaction


def compute_stats(data: StudyData, settings: AnalysisConfig | None = None) -> StudyStats:
    """Every statistic of the report, as a :class:`~.results.StudyStats` record."""
    settings = settings or AnalysisConfig()
    messages: list[str] = []
    present = set(data.lh_steps)
    steps = [int(s) for s in settings.lh_steps if s in present]
    for step in settings.lh_steps:
        if step not in present:
            messages.append(
                f"LH step {step} has no episodes (the study has LH steps "
                f"{min(present)}..{max(present)}): skipped"
            )
    results = {
        step: {m: metric_stats(data, step, m, settings, messages) for m in data.metrics}
        for step in steps
    }
    interaction = _interaction_stats(data, steps, results, messages)
    likert = likert_stats(data, settings, messages)
    return StudyStats(
        source=data.source,
        settings=settings,
        lh_steps=tuple(steps),
        reference=data.reference,
        experiments=tuple(data.experiments),
        participants=tuple(data.participants),
        results=results,
        interaction=interaction,
        likert=likert,
        messages=tuple(messages),
        decision_times=decision_times(data.steps, data.experiments),
        workload=workload_summary(data.workload, data.experiments),
        order_effects=order_effects(data.episodes, tuple(steps), data.metrics),
    )
