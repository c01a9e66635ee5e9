"""Descriptive summaries of a study's data: per experiment and LH step, per questionnaire item.

These read the data, not the tests: :func:`metric_summary` gives the numbers behind the
``<metric>_by_lh_step.png`` figures, :func:`likert_summary` those of Figure 11.
"""

from __future__ import annotations

import math
from typing import cast

import pandas as pd

from shared_autonomy.analysis.data import StudyData


def metric_summary(data: StudyData) -> pd.DataFrame:
    """Mean, SD and t-based 95 % confidence interval of every metric per experiment and LH step."""
    from scipy import stats as scipy_stats

    rows = []
    for key, group in data.episodes.groupby(["experiment", "lh_step"]):
        experiment, step = str(key[0]), int(cast(int, key[1]))
        for metric in data.metrics:
            values = group[metric].dropna().to_numpy(dtype=float)
            n = len(values)
            mean = float(values.mean()) if n else math.nan
            sd = float(values.std(ddof=1)) if n > 1 else math.nan
            half = float(scipy_stats.t.ppf(0.975, n - 1)) * sd / math.sqrt(n) if n > 1 else math.nan
            rows.append(
                {
                    "experiment": experiment,
                    "lh_step": int(step),
                    "metric": metric,
                    "n": n,
                    "mean": mean,
                    "sd": sd,
                    "ci_low": mean - half,
                    "ci_high": mean + half,
                }
            )
    order = {e: i for i, e in enumerate(data.experiments)}
    frame = pd.DataFrame(rows)
    frame["_order"] = frame["experiment"].map(order)
    frame = frame.sort_values(["metric", "_order", "lh_step"])
    return frame.drop(columns="_order").reset_index(drop=True)


def likert_summary(data: StudyData) -> pd.DataFrame:
    """Mean, median and SD of every questionnaire item per experiment (Figure 11's numbers)."""
    answers = data.questionnaire
    if answers.empty:
        return pd.DataFrame(columns=["experiment", "item", "n", "mean", "median", "sd"])
    grouped = answers.groupby(["experiment", "item"])["score"]
    frame = grouped.agg(n="count", mean="mean", median="median", sd="std").reset_index()
    return frame
