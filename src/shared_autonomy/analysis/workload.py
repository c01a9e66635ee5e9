"""Workload per experiment: the real participants' raw NASA-TLX (``[procedure] tlx``).

Per experiment, the raw TLX of each participant (the unweighted mean of the six subscales,
:func:`~shared_autonomy.study.workload.raw_tlx`) and its mean, standard deviation and count,
with each subscale's mean beside it. A study without TLX answers has none.

>>> import pandas as pd
>>> rows = [(p, "EXP-1", s, score) for p, score in (("P1", 40), ("P2", 60)) for s in _scales()]
>>> frame = pd.DataFrame(rows, columns=["participant", "experiment", "scale", "score"])
>>> [(w.experiment, w.participants, w.raw_mean, w.raw_sd) for w in workload_summary(frame)]
[('EXP-1', 2, 50.0, 14.142135623730951)]
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import pandas as pd

from shared_autonomy.analysis.data import in_study_order


def _scales() -> tuple[str, ...]:
    # Imported when used: the analysis package does not load the study runner (and its
    # database) on import.
    from shared_autonomy.study.workload import TLX_SCALES

    return tuple(TLX_SCALES)


@dataclass(frozen=True)
class Workload:
    """The raw NASA-TLX of one experiment (0 very low .. 100 very high)."""

    experiment: str
    participants: int
    raw_mean: float
    raw_sd: float | None
    """Sample standard deviation over participants (``None`` with one)."""
    scales: Mapping[str, float]
    """Each subscale's mean over participants."""


def workload_summary(frame: pd.DataFrame | None, order: Sequence[str] = ()) -> tuple[Workload, ...]:
    """Per experiment (in ``order``, then any other), from complete sets of six ratings."""
    if frame is None or frame.empty:
        return ()
    wide = frame.pivot_table(
        index=["experiment", "participant"], columns="scale", values="score", aggfunc="mean"
    )
    scales = list(_scales())
    wide = wide.reindex(columns=scales).dropna()
    if wide.empty:
        return ()
    wide["raw"] = wide[scales].mean(axis=1)
    out = []
    for name in in_study_order(wide.index.get_level_values("experiment"), order):
        rows = wide.xs(name, level="experiment")
        sd = float(rows["raw"].std(ddof=1)) if len(rows) > 1 else None
        out.append(
            Workload(
                experiment=name,
                participants=len(rows),
                raw_mean=float(rows["raw"].mean()),
                raw_sd=None if sd is None or not math.isfinite(sd) else sd,
                scales={k: float(rows[k].mean()) for k in scales},
            )
        )
    return tuple(out)


def workload_table(summary: Sequence[Workload]) -> pd.DataFrame:
    """One row per experiment: participants, raw TLX mean and SD, each subscale's mean (to
    0.01)."""
    rows = [
        {"experiment": w.experiment, "participants": w.participants,
         "raw_tlx": round(w.raw_mean, 2),
         "raw_tlx_sd": None if w.raw_sd is None else round(w.raw_sd, 2),
         **{k: round(v, 2) for k, v in w.scales.items()}}
        for w in summary
    ]  # fmt: skip
    columns = ["experiment", "participants", "raw_tlx", "raw_tlx_sd", *_scales()]
    return pd.DataFrame(rows, columns=columns)
