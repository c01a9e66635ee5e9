"""The questionnaire's statistics (paper §6.3, §7.3): reliability and effect sizes.

Cronbach's alpha per experiment, with its exact F-based 95 % interval (pingouin's
``cronbach_alpha``, computed here with the covariance of
:func:`~shared_autonomy.analysis.numeric.covariance`, which has the same bits on every CPU),
and Cohen's d between every two experiments on the Likert composite
(``pingouin.compute_effsize``, paired).

>>> cohen_d(np.array([1.0, 2.0, 3.0]), np.array([0.0, 2.0, 1.0]))
1.0
>>> alpha_and_ci(np.array([[1.0, 2.0], [2.0, 3.0], [3.0, 3.0]]))
(0.857142857142857, (-4.571, 0.996))
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd
from scipy import stats as scipy_stats

from shared_autonomy.analysis.config import AnalysisConfig
from shared_autonomy.analysis.data import StudyData, natural_key
from shared_autonomy.analysis.numeric import (
    Array,
    complete_cases,
    covariance,
    finite,
    is_constant,
    pingouin,
    quiet,
)
from shared_autonomy.analysis.results import AlphaResult, LikertResult


def cronbach_alpha(answers: pd.DataFrame, threshold: float) -> AlphaResult:
    """Cronbach's alpha of one experiment's answers (participant, item, score).

    Participants missing an item are left out (listed in ``excluded``).
    """
    wide = answers.pivot_table(index="participant", columns="item", values="score", aggfunc="mean")
    wide = wide.reindex(columns=sorted(wide.columns, key=natural_key))
    complete, excluded = complete_cases(wide, sorted(wide.index, key=natural_key))
    n, k = complete.shape

    def untestable(note: str) -> AlphaResult:
        return AlphaResult(None, None, n, k, None, excluded, False, note)

    values = complete.to_numpy(dtype=float)
    if n < 2 or k < 2:
        return untestable(f"needs at least 2 participants and 2 items (have {n} and {k})")
    if float(np.var(values.sum(axis=1), ddof=1)) == 0.0:
        return untestable("every participant has the same total score: alpha is undefined")
    alpha, ci = alpha_and_ci(values)
    alpha_value = finite(alpha)
    return AlphaResult(
        alpha=alpha_value,
        ci95=(float(ci[0]), float(ci[1])),
        n=n,
        items=k,
        reliable=None if alpha_value is None else bool(alpha_value >= threshold),
        excluded=excluded,
        testable=alpha_value is not None,
    )


def alpha_and_ci(values: Array, ci: float = 0.95) -> tuple[float, tuple[float, float]]:
    """Cronbach's alpha of a complete participants × items table, ``k/(k − 1) · (1 − tr C /
    ΣC)`` with ``C`` the items' covariance, and its exact interval from ``F(n − 1, (n − 1)(k −
    1))`` (Feldt's), rounded to 3 decimals: ``pingouin.cronbach_alpha``'s formulas."""
    n, k = values.shape
    c = covariance(values)
    with np.errstate(all="ignore"):
        alpha = k / (k - 1) * (1.0 - float(np.trace(c)) / float(c.sum()))
    tail = 1.0 - ci
    df1, df2 = n - 1, (n - 1) * (k - 1)
    lower = 1.0 - (1.0 - alpha) * scipy_stats.f.isf(tail / 2, df1, df2)
    upper = 1.0 - (1.0 - alpha) * scipy_stats.f.isf(1.0 - tail / 2, df1, df2)
    low, high = np.round([lower, upper], 3)
    return alpha, (float(low), float(high))


def cohen_d(x: np.ndarray[Any, Any], y: np.ndarray[Any, Any]) -> float | None:
    """Cohen's d of paired samples, (mean x − mean y) / √((var x + var y) / 2); None if
    undefined."""
    if len(x) < 2 or (is_constant(x) and is_constant(y)):
        return None
    with quiet():
        return finite(pingouin().compute_effsize(x, y, paired=True, eftype="cohen"))


def _alphas(
    answers: pd.DataFrame, experiments: Sequence[str], threshold: float, messages: list[str]
) -> dict[str, AlphaResult]:
    alphas: dict[str, AlphaResult] = {}
    for experiment in experiments:
        alpha = cronbach_alpha(answers[answers["experiment"] == experiment], threshold)
        for left_out in alpha.excluded:
            messages.append(
                f"Cronbach's alpha of {experiment}: participant {left_out.participant} left "
                f"out (no answer to item(s) {', '.join(left_out.missing)})"
            )
        if not alpha.testable:
            messages.append(f"Cronbach's alpha of {experiment} not testable: {alpha.note}")
        alphas[experiment] = alpha
    return alphas


def likert_stats(
    data: StudyData, settings: AnalysisConfig, messages: list[str]
) -> LikertResult | None:
    """Cronbach's alpha per experiment, composite means and the Cohen's d matrix.

    None, with a message, when the study has no questionnaire answers.
    """
    answers = data.questionnaire
    if answers.empty:
        messages.append(
            "no questionnaire answers: Cronbach's alpha, Cohen's d and the Likert figures are "
            "skipped (pass --questionnaire CSV)"
        )
        return None
    experiments = [e for e in data.experiments if e in set(answers["experiment"])]
    flags = answers["synthetic"] if "synthetic" in answers.columns else None
    synthetic = flags is not None and bool(flags.all())
    if flags is not None and bool(flags.any()) and not synthetic:
        n_synthetic = int(flags.sum())
        messages.append(
            f"the questionnaire mixes {n_synthetic} synthetic answers (simulated participants) "
            f"with {len(flags) - n_synthetic} real ones, and the tests pool the participants of "
            "both kinds: analyse them apart (`shared-autonomy analyze --kind human`, or "
            "`--kind simulated`)"
        )
    alphas = _alphas(answers, experiments, settings.reliability_threshold, messages)
    composite = answers.pivot_table(
        index="participant", columns="experiment", values="score", aggfunc="mean"
    ).reindex(columns=experiments)
    matrix: dict[str, dict[str, float | None]] = {a: {} for a in experiments}
    counts: dict[str, dict[str, int]] = {a: {} for a in experiments}
    for a in experiments:
        for b in experiments:
            both = composite[[a, b]].dropna()
            counts[a][b] = len(both)
            matrix[a][b] = 0.0 if a == b else cohen_d(both[a].to_numpy(), both[b].to_numpy())
    return LikertResult(
        items=tuple(sorted(set(answers["item"]), key=natural_key)),
        synthetic=synthetic,
        threshold=settings.reliability_threshold,
        cronbach_alpha=alphas,
        composite_means={e: finite(composite[e].mean()) for e in experiments},
        cohen_d=matrix,
        cohen_d_n=counts,
    )
