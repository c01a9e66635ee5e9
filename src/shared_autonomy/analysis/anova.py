"""The tests on the objective metrics (paper §6.3, §7.2), with pingouin.

- :func:`rm_anova`: one-way repeated-measures ANOVA with the experiment as the within-subject
  factor (``pingouin.rm_anova``: F, degrees of freedom, uncorrected and Greenhouse–Geisser
  corrected p);
- :func:`posthoc`: paired t-tests (``pingouin.ttest``) for chosen pairs, Holm-corrected across
  the testable ones (``pingouin.multicomp``);
- :func:`interaction_anova`: beyond the paper, the experiment × LH-step interaction (two-way
  repeated-measures ANOVA), which asks H2 directly.

A constant metric or a pair without variance is reported as not testable instead of failing.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np
import pandas as pd

from shared_autonomy.analysis.config import pair_key
from shared_autonomy.analysis.numeric import complete_cases, finite, is_constant, pingouin, quiet
from shared_autonomy.analysis.results import AnovaResult, InteractionResult, PairTest


def _untestable_anova(n: int, k: int, note: str) -> AnovaResult:
    return AnovaResult(None, k - 1, (k - 1) * (n - 1), None, None, None, n, False, note)


def _long_frame(wide: pd.DataFrame) -> pd.DataFrame:
    n, k = wide.shape
    return pd.DataFrame(
        {
            "participant": np.repeat(np.asarray(wide.index, dtype=str), k),
            "experiment": np.tile(np.asarray(wide.columns, dtype=str), n),
            "value": wide.to_numpy(dtype=float).ravel(),
        }
    )


def rm_anova(wide: pd.DataFrame) -> AnovaResult:
    """One-way repeated-measures ANOVA over the columns of a complete participants × levels
    table."""
    n, k = wide.shape
    values = wide.to_numpy(dtype=float)
    if n < 2 or k < 2:
        return _untestable_anova(
            n,
            k,
            f"needs at least 2 participants with every experiment and 2 experiments "
            f"(have {n} and {k})",
        )
    if values.size == 0 or not np.isfinite(values).any():
        return _untestable_anova(n, k, "the metric has no values in these cells")
    if is_constant(values):
        return _untestable_anova(
            n, k, f"the metric is constant ({values.flat[0]:g}) in every cell: no variance"
        )
    with quiet():
        table = pingouin().rm_anova(
            data=_long_frame(wide),
            dv="value",
            within="experiment",
            subject="participant",
            correction=True,
        )
    row = table.iloc[0]
    f_value = finite(row.get("F", math.nan))
    if f_value is None:
        return _untestable_anova(
            n,
            k,
            "no within-subject error variance (each participant's values differ between "
            "experiments by the same amounts): F is undefined",
        )
    p = finite(row["p_unc"])
    p_gg = finite(row.get("p_GG_corr", p if p is not None else math.nan))
    return AnovaResult(
        F=f_value,
        df1=int(row["ddof1"]),
        df2=int(row["ddof2"]),
        p=p,
        p_gg=p if k == 2 else p_gg,
        eps=finite(row.get("eps", 1.0)),
        n=n,
        testable=True,
    )


def _paired_t(x: np.ndarray[Any, Any], y: np.ndarray[Any, Any], a: str, b: str) -> PairTest:
    """The uncorrected paired t-test of one pair (``p_holm`` and ``significant`` unset)."""
    base = PairTest(
        a, b, float(np.mean(x)), float(np.mean(y)), t=None, dof=len(x) - 1, p_unc=None,
        p_holm=None, significant=False, testable=False,
    )  # fmt: skip
    diff = x - y
    if len(x) < 2:
        return replace(base, note="needs at least 2 participants")
    if is_constant(diff):
        return replace(
            base, note=f"{a} − {b} is {diff[0]:g} for every participant: no variance to test"
        )
    with quiet():
        test = pingouin().ttest(x, y, paired=True).iloc[0]
    t, dof, p_unc = float(test["T"]), int(test["dof"]), float(test["p_val"])
    return replace(base, t=t, dof=dof, p_unc=p_unc, testable=True)


def posthoc(
    wide: pd.DataFrame, pairs: Sequence[tuple[str, str]], alpha: float
) -> dict[str, PairTest]:
    """Paired t-tests for ``pairs`` on a complete table, Holm-corrected across the testable ones.

    Keyed ``a vs b`` (:func:`~.settings.pair_key`), in the order of ``pairs``.
    """
    out = {
        pair_key(a, b): _paired_t(
            wide[a].to_numpy(dtype=float), wide[b].to_numpy(dtype=float), a, b
        )
        for a, b in pairs
    }
    tested = [key for key, test in out.items() if test.testable]
    if tested:
        with quiet():
            _, corrected = pingouin().multicomp([out[k].p_unc for k in tested], method="holm")
        for key, p_holm in zip(tested, corrected, strict=True):
            out[key] = replace(out[key], p_holm=float(p_holm), significant=bool(p_holm < alpha))
    return out


def interaction_anova(
    episodes: pd.DataFrame,
    metric: str,
    lh_steps: Sequence[int],
    experiments: Sequence[str],
    everyone: Sequence[str],
) -> InteractionResult:
    """Experiment × LH-step repeated-measures ANOVA on ``metric`` at ``lh_steps``.

    A significant interaction means the experiments' channels change how the metric moves
    between the LH steps, i.e. how long-horizon fine-tuning proceeds (H2).
    """
    rows = episodes[episodes["lh_step"].isin(list(lh_steps))]
    wide = rows.pivot_table(
        index="participant", columns=["experiment", "lh_step"], values=metric, aggfunc="first"
    )
    columns = pd.MultiIndex.from_product([list(experiments), list(lh_steps)])
    complete, excluded = complete_cases(wide.reindex(columns=columns), everyone)
    steps = tuple(int(s) for s in lh_steps)

    def untestable(note: str) -> InteractionResult:
        return InteractionResult(
            steps, None, None, None, None, None, len(complete), excluded, False, note
        )

    values = complete.to_numpy(dtype=float)
    if len(complete) < 2:
        return untestable(f"needs at least 2 participants with every cell (have {len(complete)})")
    if values.size == 0 or not np.isfinite(values).any():
        return untestable("the metric has no values in these cells")
    if is_constant(values):
        return untestable(f"the metric is constant ({values.flat[0]:g}) in every cell: no variance")
    keep = rows["participant"].isin(set(complete.index)) & rows["experiment"].isin(
        list(experiments)
    )
    long = rows[keep].rename(columns={metric: "value"})
    with quiet():
        table = pingouin().rm_anova(
            data=long[["participant", "experiment", "lh_step", "value"]],
            dv="value",
            within=["experiment", "lh_step"],
            subject="participant",
            correction=True,
        )
    row = table.iloc[-1]
    f_value = finite(row.get("F", math.nan))
    if f_value is None:
        return untestable("no within-subject error variance for the interaction: F is undefined")
    p = finite(row["p_unc"])
    p_gg = finite(row["p_GG_corr"]) if "p_GG_corr" in row.index else p
    return InteractionResult(
        lh_steps=steps,
        F=f_value,
        df1=int(row["ddof1"]),
        df2=int(row["ddof2"]),
        p=p,
        p_gg=p if p_gg is None else p_gg,
        n=len(complete),
        excluded=excluded,
        testable=True,
    )
