"""Analysis and report of a study (paper §6.3, §7.2–7.3): statistics, tables, figures, HTML.

Load any study with :func:`load_study` (an episode CSV, an export directory or a study
database) or build a :class:`StudyData` from DataFrames, then call :func:`analyze`::

    from shared_autonomy.analysis import analyze, load_study
    analysis = analyze(load_study("study_export/"), "analysis/", lh_steps=(1, 9), pairs="paper")
    analysis.stats.results[1]["satisfaction"].anova.p      # typed records, not dicts
    analysis.hypotheses["H1a"].verdict

The results are frozen dataclasses (:mod:`~shared_autonomy.analysis.results`:
:class:`StudyStats`, ``MetricResult``, ``AnovaResult``, ``PairTest`` …; :class:`Analysis`);
tidy DataFrames of them come from :mod:`~shared_autonomy.analysis.tables` (``anova_frame``,
``posthoc_frame``). They become JSON only where ``stats.json`` is written
(:mod:`~shared_autonomy.analysis.stats_json`), with the records' field names as its keys.

Where each idea lives: ``data`` (:class:`StudyData`, its columns) and ``load``
(:func:`load_study`); ``metrics`` and ``settings``; ``anova`` and ``likert`` (the tests),
``stats`` (:func:`compute_stats`), ``results`` (the records); ``hypotheses`` and
``reproduction`` (the verdicts); ``formatting``, ``summary``, ``tables``, ``figures``,
``report`` (HTML), ``stats_json``; ``pipeline`` (:func:`analyze`).

The command line does the same: ``shared-autonomy analyze INPUT --out DIR``.

Files written into the output directory:

============================  ===============================================================
``stats.json``                every statistic (shape below)
``tables.md``                 Tables 4/5 per LH step with the ANOVAs, interaction, paper vs
                              ours, Cronbach's alpha and the Cohen's d matrix
``anova.csv``                 one row per LH step and metric: n, F, df1, df2, p, p_gg, eps …
``posthoc.csv``               one row per LH step, metric and pair: means, t, dof, p_unc, p_holm
``table_lh_step_<k>.csv``     Table 4/5 layout of LH step k (cells as in ``tables.md``)
``interaction.csv``           experiment × LH step ANOVA per metric (two or more LH steps)
``metric_summary.csv``        n, mean, sd, 95 % CI per experiment, LH step and metric (the
                              per-length rates too, when the episodes carry them)
``reference_comparison.csv``  the paper's means and ANOVA p beside ours (EXP-1..EXP-5 only)
``reproduction.csv``          the 32 cells of Tables 4/5: the paper's verdict beside ours, the
                              means side by side (EXP-1..EXP-5 at LH steps 1 and 9 only)
``cronbach_alpha.csv``        alpha, 95 % CI and the 0.7 threshold per experiment
``cohen_d.csv``               Cohen's d matrix (row − column) on the Likert composite
``likert_summary.csv``        n, mean, median, sd per experiment and item
``<metric>_by_lh_step.png``   metric against LH step per experiment with 95 % bands
``shft_step.png``             Figure 9 (only when the steps have a SHFT record)
``cohen_d.png``               Figure 10;  ``likert_items.png``: Figure 11
``report.html``               one self-contained page with all of the above
============================  ===============================================================

The shape of ``stats.json`` (null wherever a value is undefined)::

    {
      "schema": 1,
      "source": "study_export/",
      "settings": {"lh_steps": [1, 9], "pairs": "paper", "alpha": 0.05,
                   "reliability_threshold": 0.7, "anova_gate": "p", "reference": "EXP-5"},
      "experiments": ["EXP-1", ..., "EXP-5"],
      "participants": ["P01", ...],
      "results": {                                   # one entry per analysed LH step
        "1": {
          "satisfaction": {                          # also override_rate, task_return,
                                                     # episode_length (and satisfaction_per_length,
                                                     # override_rate_per_length when present)
            "n": 10,                                 # participants in the test
            "participants": ["P01", ...],
            "excluded": [{"participant": "P03", "missing": ["EXP-2"]}],
            "means": {"EXP-1": 0.42, ...},           # over the participants in the test
            "anova": {"F": 12.3, "df1": 4, "df2": 36, "p": 1.2e-06, "p_gg": 3.4e-05,
                      "eps": 0.61, "n": 10, "testable": true, "note": ""},
            "significant": true,                     # anova[anova_gate] < alpha
            "posthoc": {                             # empty unless significant
              "EXP-1 vs EXP-5": {"a": "EXP-1", "b": "EXP-5", "mean_a": 0.42, "mean_b": 0.78,
                                 "t": -6.1, "dof": 9, "p_unc": 0.0002, "p_holm": 0.0008,
                                 "significant": true, "testable": true, "note": ""},
              ...}}}},
      "interaction": {                               # experiment × LH step, per metric
        "satisfaction": {"lh_steps": [1, 9], "F": 3.1, "df1": 4, "df2": 36, "p": 0.03,
                         "p_gg": 0.05, "n": 10, "excluded": [], "testable": true, "note": ""}},
      "likert": {                                    # null without questionnaire answers
        "items": ["1", ..., "5"], "synthetic": true, "threshold": 0.7,
        "cronbach_alpha": {"EXP-1": {"alpha": 0.91, "ci95": [0.80, 0.97], "n": 10,
                                     "items": 5, "reliable": true, "excluded": [],
                                     "testable": true, "note": ""}},
        "composite_means": {"EXP-1": 4.2, ...},
        "cohen_d": {"EXP-5": {"EXP-1": 1.5, ...}, ...},   # d[row][column] = row − column
        "cohen_d_n": {"EXP-5": {"EXP-1": 10, ...}, ...}},
      "hypotheses": {"H1a": {"statement": "...", "verdict": "supported", "lh_step": 1,
                             "evidence": ["..."]}, "H1b": {...}, "H2": {...}},
      "reproduction": {                              # Tables 4/5 beside ours (reproduction.py)
        "available": true,                           # false: {"available": false, "reason": ...}
        "cells": 32, "agree": 27,
        "per_cell": [{"lh_step": 1, "metric": "satisfaction", "pair": "EXP-1 vs EXP-5",
                      "paper": "S", "ours": "S", "agree": true,   # ours: S, S (EXP-5 worse),
                      "paper_means": [0.423, 0.778],              # NS or no data
                      "our_means": [0.52, 0.76], "p_holm": 1.2e-06}, ...],
        "hypotheses": {"H1a": {"name": "H1a", "criterion": "...", "verdict": "supported",
                               "paper": "supported", "detail": {"satisfaction": true, ...}},
                       "H1b": {...}, "H2": {...}},     # by the paper's own criteria (§7.2)
        "notes": []},                                # where our tests differ from the paper's
      "messages": ["LH step 1, satisfaction: participant P03 left out (no value for EXP-2); ..."],
      "files": ["anova.csv", ..., "stats.json"]
    }

Verdicts are one of ``supported``, ``partially supported``, ``not supported``, ``not
testable``; :mod:`shared_autonomy.analysis.hypotheses` gives the rules. Under
``reproduction``, the same hypotheses are judged by the paper's own criteria, given in
:mod:`shared_autonomy.analysis.reproduction`.

>>> AnalysisConfig().lh_steps, AnalysisConfig().pairs
((1, 9), 'paper')
"""

from __future__ import annotations

from shared_autonomy.analysis.config import AnalysisConfig
from shared_autonomy.analysis.data import StudyData
from shared_autonomy.analysis.load import load_study
from shared_autonomy.analysis.metrics import METRICS
from shared_autonomy.analysis.pipeline import Analysis, analyze
from shared_autonomy.analysis.results import StudyStats
from shared_autonomy.analysis.stats import compute_stats
from shared_autonomy.analysis.stats_json import stats_json

__all__ = [
    "METRICS",
    "Analysis",
    "AnalysisConfig",
    "StudyData",
    "StudyStats",
    "analyze",
    "compute_stats",
    "load_study",
    "stats_json",
]
