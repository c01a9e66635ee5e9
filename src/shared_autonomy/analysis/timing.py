"""Decision times per experiment: how long real participants took to answer the prompts.

The study database stores, for every step record of a real participant, how long the person
took to answer the prompt that produced it (``decision_s``; the plan-start prompt's time in
``plan_decision_s``; :mod:`shared_autonomy.session.timing`). Simulated participants have none,
and a study without them gets no section.

>>> import pandas as pd
>>> steps = pd.DataFrame({"participant": ["P1", "P1", "P2"], "experiment": ["EXP-1"] * 3,
...     "decision_s": [1.0, 2.0, 4.0], "plan_decision_s": [None, None, None]})
>>> [(t.experiment, t.participants, t.answers, t.median_s) for t in decision_times(steps)]
[('EXP-1', 2, 3, 2.0)]
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import pandas as pd

from shared_autonomy.analysis.data import in_study_order


@dataclass(frozen=True)
class DecisionTime:
    """The decision times of one experiment's answers, s."""

    experiment: str
    participants: int
    answers: int
    """Answered prompts that produced a record (proposals, direct actions after overrides)."""
    median_s: float
    mean_s: float
    p90_s: float
    participant_median_s: float
    """The median over participants of each participant's own median (every person weighs
    the same, however many prompts they answered)."""
    plan_median_s: float | None
    """Median decision time at the start of a plan (EXP-4, EXP-5), if any."""


def decision_times(
    steps: pd.DataFrame | None, order: Sequence[str] = ()
) -> tuple[DecisionTime, ...]:
    """Per experiment (in ``order``, then any other), the decision times of the records that
    carry one; empty without any."""
    if steps is None or "decision_s" not in steps.columns:
        return ()
    timed = steps[pd.to_numeric(steps["decision_s"], errors="coerce").notna()]
    if timed.empty:
        return ()
    out = []
    for name in in_study_order(timed["experiment"].astype(str), order):
        rows = timed[timed["experiment"].astype(str) == name]
        values = pd.to_numeric(rows["decision_s"]).astype(float)
        plan = pd.Series(dtype=float)
        if "plan_decision_s" in rows.columns:
            plan = pd.to_numeric(rows["plan_decision_s"], errors="coerce").dropna()
        per_person = values.groupby(rows["participant"].astype(str)).median()
        out.append(
            DecisionTime(
                experiment=name,
                participants=int(per_person.size),
                answers=int(values.size),
                median_s=float(values.median()),
                mean_s=float(values.mean()),
                p90_s=float(values.quantile(0.9)),
                participant_median_s=float(per_person.median()),
                plan_median_s=float(plan.median()) if plan.size else None,
            )
        )
    return tuple(out)


def decision_table(times: Sequence[DecisionTime]) -> pd.DataFrame:
    """The decision times as a table, rounded to ms (``decision_times.csv``, the report)."""
    rows = []
    for t in times:
        row = asdict(t)
        for key, value in row.items():
            if isinstance(value, float) and math.isfinite(value):
                row[key] = round(value, 3)
        rows.append(row)
    return pd.DataFrame(rows, columns=[f for f in DecisionTime.__dataclass_fields__])
