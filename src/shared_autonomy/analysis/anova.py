"""The tests on the objective metrics (paper §6.3, §7.2), in numpy and scipy.

- :func:`rm_anova`: one-way repeated-measures ANOVA with the experiment as the within-subject
  factor (F, degrees of freedom, uncorrected and Greenhouse–Geisser corrected p);
- :func:`posthoc`: paired t-tests for chosen pairs, Holm-corrected across the testable ones;
- :func:`interaction_anova`: beyond the paper, the experiment × LH-step interaction (two-way
  repeated-measures ANOVA), which asks H2 directly.

The formulas are pingouin's (``rm_anova``, ``rm_anova2``, ``ttest``, ``multicomp``), which
this module called until issue 17: the issue's power analysis (20 replicates) runs them about
4,600 times, and on a study's small tables pingouin's pandas work cost far more than the
arithmetic. The test suite holds them to pingouin and statsmodels' ``AnovaRM`` on the same
tables (``tests/analysis/test_anova_reference.py``).
A constant metric, a pair without variance, or a table without within-subject error variance
is reported as not testable instead of failing.

>>> wide = pd.DataFrame({"A": [1.0, 2.0, 3.0], "B": [2.0, 2.5, 4.5], "C": [3.0, 4.0, 4.0]})
>>> result = rm_anova(wide)
>>> (result.df1, result.df2), round(result.F, 4), round(result.p, 4), round(result.p_gg, 4)
((2, 4), 7.6, 0.0434, 0.1053)
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace

import numpy as np
import pandas as pd
from scipy import stats as scipy_stats

from shared_autonomy.analysis.config import pair_key
from shared_autonomy.analysis.numeric import (
    Array,
    complete_cases,
    covariance,
    finite,
    is_constant,
    product,
)
from shared_autonomy.analysis.results import AnovaResult, InteractionResult, PairTest


def _untestable_anova(n: int, k: int, note: str) -> AnovaResult:
    """A test that cannot be run; its degrees of freedom are ``None`` where the design has
    none (fewer than 2 participants or experiments: they would read 2, −2)."""
    if n < 2 or k < 2:
        return AnovaResult(None, None, None, None, None, None, n, False, note)
    return AnovaResult(None, k - 1, (k - 1) * (n - 1), None, None, None, n, False, note)


def _no_error_variance(ss_error: float, values: Array) -> bool:
    """Whether the residuals are zero up to rounding at the values' scale (the rule of
    :func:`~.numeric.is_constant`): F is then undefined."""
    scale = max(1.0, float(np.max(np.abs(values))))
    return not ss_error > (1e-12 * scale) ** 2 * values.size


def _gg_epsilon(values: Array, projection: Array) -> float:
    """Greenhouse–Geisser ε of the contrasts ``projection`` spans (an orthogonal projector
    onto them, of rank ``d``): ``tr(D)² / (d · tr(D²))`` with ``D = P S P``, ``S`` the
    covariance of the columns; 1 when ``d ≤ 1``. Summed without BLAS, so that ε has the same
    bits on every CPU (:mod:`~shared_autonomy.analysis.numeric`)."""
    d = round(float(np.trace(projection)))
    if d <= 1:
        return 1.0
    centred = product(product(projection, covariance(values)), projection)
    square = float(np.sum(centred * centred))
    if square == 0.0:
        return 1.0
    return min(float(np.trace(centred)) ** 2 / (d * square), 1.0)


def _centring(k: int) -> Array:
    """The projector onto the contrasts of ``k`` levels (``I − J/k``)."""
    projector: Array = np.eye(k) - np.full((k, k), 1.0 / k)
    return projector


def _f_test(f_value: float, df1: int, df2: int, eps: float) -> tuple[float | None, float | None]:
    """Uncorrected and Greenhouse–Geisser corrected p of ``F(df1, df2)``."""
    p = finite(scipy_stats.f.sf(f_value, df1, df2))
    p_gg = finite(scipy_stats.f.sf(f_value, max(df1 * eps, 1.0), max(df2 * eps, 1.0)))
    return p, p_gg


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
    grand = values.mean()
    levels, subjects = values.mean(axis=0), values.mean(axis=1)
    ss_effect = n * float(np.sum((levels - grand) ** 2))
    ss_error = float(np.sum((values - levels - subjects[:, None] + grand) ** 2))
    if _no_error_variance(ss_error, values):
        return _untestable_anova(
            n,
            k,
            "no within-subject error variance (each participant's values differ between "
            "experiments by the same amounts): F is undefined",
        )
    df1, df2 = k - 1, (k - 1) * (n - 1)
    f_value = (ss_effect / df1) / (ss_error / df2)
    eps = _gg_epsilon(values, _centring(k))
    p, p_gg = _f_test(f_value, df1, df2, eps)
    return AnovaResult(
        F=f_value, df1=df1, df2=df2, p=p, p_gg=p if k == 2 else p_gg, eps=eps, n=n,
        testable=True,
    )  # fmt: skip


def _paired_t(x: Array, y: Array, a: str, b: str) -> PairTest:
    """The uncorrected two-sided paired t-test of one pair (``p_holm`` and ``significant``
    unset)."""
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
    dof = len(diff) - 1
    t = float(np.mean(diff) / (np.std(diff, ddof=1) / math.sqrt(len(diff))))
    p_unc = float(min(2.0 * scipy_stats.t.sf(abs(t), dof), 1.0))
    return replace(base, t=t, dof=dof, p_unc=p_unc, testable=True)


def holm(p_values: Sequence[float]) -> list[float]:
    """Holm–Bonferroni adjusted p-values, in the order given.

    >>> holm([0.04, 0.01, 0.03])
    [0.06, 0.03, 0.06]
    """
    m = len(p_values)
    order = sorted(range(m), key=lambda i: p_values[i])
    adjusted = [0.0] * m
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min((m - rank) * p_values[i], 1.0))
        adjusted[i] = running
    return adjusted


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
    corrected = holm([out[k].p_unc or 0.0 for k in tested])
    for key, p_holm in zip(tested, corrected, strict=True):
        out[key] = replace(out[key], p_holm=p_holm, significant=bool(p_holm < alpha))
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
        index="participant", columns=["experiment", "lh_step"], values=metric, aggfunc="mean"
    )
    columns = pd.MultiIndex.from_product([list(experiments), list(lh_steps)])
    complete, excluded = complete_cases(wide.reindex(columns=columns), everyone)
    steps = tuple(int(s) for s in lh_steps)

    def untestable(note: str) -> InteractionResult:
        return InteractionResult(
            steps, None, None, None, None, None, len(complete), excluded, False, note
        )

    values = complete.to_numpy(dtype=float)
    n, a, b = len(complete), len(experiments), len(steps)
    if n < 2:
        return untestable(f"needs at least 2 participants with every cell (have {n})")
    if values.size == 0 or not np.isfinite(values).any():
        return untestable("the metric has no values in these cells")
    if is_constant(values):
        return untestable(f"the metric is constant ({values.flat[0]:g}) in every cell: no variance")
    if a < 2 or b < 2:
        return untestable(f"needs at least 2 experiments and 2 LH steps (have {a} and {b})")
    cube = values.reshape(n, a, b)
    grand = cube.mean()
    by_a, by_b, by_ab = cube.mean(axis=(0, 2)), cube.mean(axis=(0, 1)), cube.mean(axis=0)
    by_s, by_as, by_bs = cube.mean(axis=(1, 2)), cube.mean(axis=2), cube.mean(axis=1)
    effect = by_ab - by_a[:, None] - by_b[None, :] + grand
    residual = (
        cube - by_as[:, :, None] - by_bs[:, None, :] - by_ab[None] + by_s[:, None, None]
        + by_a[None, :, None] + by_b[None, None, :] - grand
    )  # fmt: skip
    ss_effect = n * float(np.sum(effect**2))
    ss_error = float(np.sum(residual**2))
    if _no_error_variance(ss_error, values):
        return untestable("no within-subject error variance for the interaction: F is undefined")
    df1, df2 = (a - 1) * (b - 1), (a - 1) * (b - 1) * (n - 1)
    f_value = (ss_effect / df1) / (ss_error / df2)
    eps = _gg_epsilon(values, np.kron(_centring(a), _centring(b)))
    p, p_gg = _f_test(f_value, df1, df2, eps)
    return InteractionResult(
        lh_steps=steps,
        F=f_value,
        df1=df1,
        df2=df2,
        p=p,
        p_gg=p if p_gg is None else p_gg,
        n=n,
        excluded=excluded,
        testable=True,
    )
