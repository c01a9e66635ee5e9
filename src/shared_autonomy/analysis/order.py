"""Order effects: does an experiment's place in a participant's order change the metrics?

When the participants ran the experiments in different orders (``[procedure] order =
"latin"``), each objective metric at each analysed LH step is tested with the *position*
(1st, 2nd, … experiment of the participant) as the within-subject factor: the same one-way
repeated-measures ANOVA as the experiments' (:func:`~shared_autonomy.analysis.anova.rm_anova`).
With a balanced Latin square every experiment appears equally often at every position, so a
position effect is learning or fatigue, not a condition. With one fixed order (the paper's)
position and experiment are the same factor and nothing is tested.

>>> import pandas as pd
>>> episodes = pd.DataFrame({"participant": ["P1", "P1", "P2", "P2"],
...     "experiment": ["EXP-1", "EXP-2", "EXP-1", "EXP-2"], "position": [0, 1, 1, 0]})
>>> order_varied(episodes), order_varied(episodes.assign(position=[0, 1, 0, 1]))
(True, False)
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import pandas as pd

from shared_autonomy.analysis.anova import rm_anova
from shared_autonomy.analysis.results import AnovaResult


def order_varied(episodes: pd.DataFrame) -> bool:
    """The episodes carry each run's position and some experiment was run at two positions."""
    if "position" not in episodes.columns or episodes.empty:
        return False
    positions = pd.to_numeric(episodes["position"], errors="coerce")
    if positions.isna().any():  # an export edited by hand: no order to test
        return False
    return bool(positions.groupby(episodes["experiment"]).nunique().max() > 1)


def order_table(effects: Mapping[int, Mapping[str, AnovaResult]]) -> pd.DataFrame:
    """One row per LH step and metric: F, degrees of freedom, p (Greenhouse–Geisser), n."""
    rows = [
        {"lh_step": step, "metric": metric, "F": _round(t.F), "df1": t.df1, "df2": t.df2,
         "p_gg": _round(t.p_gg), "n": t.n, "note": t.note}
        for step, tests in effects.items()
        for metric, t in tests.items()
    ]  # fmt: skip
    return pd.DataFrame(rows, columns=["lh_step", "metric", "F", "df1", "df2", "p_gg", "n", "note"])


def _round(value: float | None) -> float | None:
    return None if value is None else round(value, 4)


def order_effects(
    episodes: pd.DataFrame, lh_steps: Sequence[int], metrics: Sequence[str]
) -> Mapping[int, Mapping[str, AnovaResult]]:
    """LH step → metric → the position's RM-ANOVA (empty when the order did not vary)."""
    if not order_varied(episodes):
        return {}
    out: dict[int, dict[str, AnovaResult]] = {}
    for step in lh_steps:
        rows = episodes[episodes["lh_step"] == step]
        if rows.empty:
            continue
        out[int(step)] = {}
        for metric in metrics:
            wide = rows.assign(position=pd.to_numeric(rows["position"])).pivot_table(
                index="participant", columns="position", values=metric, aggfunc="mean"
            )
            wide.columns = [f"position {int(c) + 1}" for c in wide.columns]
            out[int(step)][metric] = rm_anova(wide.dropna())
    return out
