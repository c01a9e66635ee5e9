"""From the replicates to the power: shares with binomial intervals, and the analytic power.

The simulated power of a test at ``n`` participants is the share of replicates in which it
came out significant, with its exact (Clopper–Pearson) 95 % interval. Beside each ANOVA's
simulated power is the analytic power of the one-way repeated-measures ANOVA
(``pingouin.power_rm_anova``, G*Power's formula) at the effect the simulation shows, pooled
over every participant of every replicate: the spread of the experiments' means against the
within-experiment spread (η² = f² / (1 + f²), f = σ_means / σ) and the average correlation
between the experiments (r-to-z averaged). The analytic figure assumes compound symmetry and
normal errors; where the two disagree, the simulation is the one that ran the tests.

>>> clopper_pearson(0, 20)[0], round(clopper_pearson(10, 20)[1], 3)
(0.0, 0.728)
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import stats as scipy_stats

from shared_autonomy.analysis.metrics import METRICS, PER_LENGTH_METRICS
from shared_autonomy.analysis.numeric import covariance
from shared_autonomy.power.config import PowerConfig

LEVEL = 0.95
"""Coverage of the binomial interval around each simulated power."""


def clopper_pearson(k: int, n: int, level: float = LEVEL) -> tuple[float, float]:
    """Exact binomial interval of a share ``k / n`` (conservative: covers at least ``level``)."""
    tail = (1.0 - level) / 2.0
    low = 0.0 if k == 0 else float(scipy_stats.beta.ppf(tail, k, n - k + 1))
    high = 1.0 if k == n else float(scipy_stats.beta.ppf(1.0 - tail, k + 1, n - k))
    return low, high


@dataclass(frozen=True)
class Effect:
    """The effect one ANOVA sees in the whole simulated population (all replicates pooled)."""

    eta_squared: float
    """G*Power's η² = f² / (1 + f²), with f = σ of the experiments' means / within-σ."""
    corr: float
    """Average correlation between the experiments (r-to-z averaged; 0 where undefined)."""
    n: int
    """Participants pooled."""


def effect_of(cells: NDArray[np.float64]) -> Effect | None:
    """The effect in a participants × experiments table (``None``: no within-spread)."""
    n, k = cells.shape
    if n < 3 or k < 2:
        return None
    means = cells.mean(axis=0)
    within = float(cells.var(axis=0, ddof=1).mean())
    if not within > 0.0:
        return None
    f_squared = float(np.mean((means - means.mean()) ** 2)) / within
    # np.corrcoef's formula, over the covariance that has the same bits on every CPU.
    c = covariance(cells)
    sd = np.sqrt(np.diag(c))
    with np.errstate(invalid="ignore", divide="ignore"):
        correlation = c / sd[:, None] / sd[None, :]
    pairs = correlation[np.triu_indices(k, 1)]
    pairs = np.clip(pairs[np.isfinite(pairs)], -0.999, 0.999)
    corr = float(np.tanh(np.arctanh(pairs).mean())) if pairs.size else 0.0
    return Effect(eta_squared=f_squared / (1.0 + f_squared), corr=corr, n=n)


def analytic_power(effect: Effect, m: int, n: int, alpha: float) -> float:
    """``pingouin.power_rm_anova`` at this effect, ``m`` experiments and ``n`` participants."""
    import pingouin

    if effect.eta_squared <= 0.0:
        return alpha
    return float(
        pingouin.power_rm_anova(
            eta_squared=min(effect.eta_squared, 0.999), m=m, n=n, corr=effect.corr, alpha=alpha
        )
    )


@dataclass(frozen=True)
class PowerSetting:
    """The power of every test at one participant count."""

    participants: int
    replicates: int
    significant: Mapping[str, int]
    """Replicates in which the test came out significant."""
    analytic: Mapping[str, float]
    """The analytic RM-ANOVA power, per ANOVA."""

    def power(self, test: str) -> float:
        return self.significant[test] / self.replicates

    def ci(self, test: str) -> tuple[float, float]:
        return clopper_pearson(self.significant[test], self.replicates)


@dataclass(frozen=True)
class PowerResult:
    """A power analysis's answer: per participant count and test, how often it is found."""

    config: PowerConfig
    settings: tuple[PowerSetting, ...]
    effects: Mapping[str, Effect]
    tests: tuple[str, ...]
    """Every test's name: the hypotheses, ``anova/<metric>/lh<k>``,
    ``posthoc/<metric>/lh<k>/<a> vs <b>``, ``interaction/<metric>``."""

    def to_json(self) -> dict[str, Any]:
        """The content of ``power.json``."""
        config = self.config
        return {
            "schema": 1,
            "replicates": config.replicates,
            "seed": config.study.seed,
            "experiments": list(config.study.experiments),
            "episodes": config.study.episodes,
            "lh_steps": list(config.lh_steps),
            "alpha": config.alpha,
            "ci_level": LEVEL,
            "ci_method": "clopper-pearson",
            "hypothesis_power": "share of replicates whose verdict is 'supported'",
            "settings": [
                {
                    "participants": s.participants,
                    "replicates": s.replicates,
                    "power": {t: s.power(t) for t in self.tests},
                    "ci": {t: list(s.ci(t)) for t in self.tests},
                    "analytic": dict(s.analytic),
                }
                for s in self.settings
            ],
            "effects": {
                t: {"eta_squared": e.eta_squared, "corr": e.corr, "n": e.n}
                for t, e in self.effects.items()
            },
        }

    def rows(self) -> list[dict[str, Any]]:
        """One row per participant count and test: the content of ``power.csv``."""
        out = []
        for s in self.settings:
            for test in self.tests:
                low, high = s.ci(test)
                out.append(
                    {
                        "participants": s.participants,
                        "test": test,
                        "kind": test.split("/")[0] if "/" in test else "hypothesis",
                        "replicates": s.replicates,
                        "significant": s.significant[test],
                        "power": s.power(test),
                        "ci_low": low,
                        "ci_high": high,
                        "analytic_power": s.analytic.get(test, math.nan),
                    }
                )
        return out


def ordered_tests(
    tests: Iterable[str], judged: Sequence[str] = (), experiments: Sequence[str] = ()
) -> tuple[str, ...]:
    """``tests`` in the order one analysis gives them, whatever order they came in (a record
    read back from its JSON file has its keys sorted): the judged hypotheses, then per LH
    step each metric's ANOVA and its post-hoc pairs (in the order of ``experiments``), then the
    interactions.

    >>> ordered_tests(["interaction/satisfaction", "anova/task_return/lh1", "H1a",
    ...                "anova/satisfaction/lh1"], ["H1a"])
    ('H1a', 'anova/satisfaction/lh1', 'anova/task_return/lh1', 'interaction/satisfaction')
    >>> pairs = ["posthoc/task_return/lh1/E2 vs E3", "posthoc/task_return/lh1/E10 vs E3"]
    >>> ordered_tests(pairs, experiments=["E2", "E10", "E3"])[0]  # not alphabetical
    'posthoc/task_return/lh1/E2 vs E3'
    """
    metrics = (*METRICS, *PER_LENGTH_METRICS)

    def rank(metric: str) -> tuple[int, str]:
        return (metrics.index(metric), "") if metric in metrics else (len(metrics), metric)

    def pair_rank(parts: list[str]) -> tuple[Any, ...]:
        """A post-hoc pair by its experiments' places in the study (``pairs_for``'s order)."""
        pair = "/".join(parts[3:])
        a, _, b = pair.partition(" vs ")
        if a in experiments and b in experiments:
            return (0, experiments.index(a), experiments.index(b))
        return (1, pair)

    def key(test: str) -> tuple[Any, ...]:
        if test in judged:
            return (0, list(judged).index(test))
        parts = test.split("/")
        if parts[0] in ("anova", "posthoc") and len(parts) >= 3 and parts[2][2:].isdigit():
            return (1, int(parts[2][2:]), rank(parts[1]), parts[0] == "posthoc", pair_rank(parts))
        if parts[0] == "interaction" and len(parts) == 2:
            return (2, rank(parts[1]))
        return (3, test)

    return tuple(sorted(tests, key=key))


def summarise(config: PowerConfig, records: Sequence[Mapping[str, Any]]) -> PowerResult:
    """The power of every test from the replicates' records (the first ``replicates``)."""
    records = list(records)[: config.replicates]
    if len(records) < config.replicates:
        raise ValueError(f"{len(records)} replicate records for {config.replicates} replicates")
    tests = ordered_tests(
        records[0]["significant"][str(config.participants[0])],
        config.judged,
        config.study.experiments,
    )
    effects = {}
    for test in records[0]["cells"]:
        pooled = [np.asarray(r["cells"][test], dtype=float) for r in records]
        stacked = np.concatenate([c for c in pooled if c.size], axis=0) if pooled else None
        effect = None if stacked is None or stacked.ndim != 2 else effect_of(stacked)
        if effect is not None:
            effects[test] = effect
    m = len(config.study.experiments)
    settings = []
    for n in config.participants:
        counts = {t: sum(bool(r["significant"][str(n)].get(t)) for r in records) for t in tests}
        analytic = {
            t: analytic_power(e, m, n, config.alpha) for t, e in effects.items() if t in counts
        }
        settings.append(PowerSetting(n, len(records), counts, analytic))
    return PowerResult(config, tuple(settings), effects, tests)
