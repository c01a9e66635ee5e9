"""The numpy ANOVAs, t-tests and Holm correction of :mod:`shared_autonomy.analysis.anova`
against pingouin, which computed them until issue 17, on random tables of the shapes a study
has (2–5 experiments, 2–24 participants, 2–3 LH steps), with ties and skew as in the metrics;
Cronbach's alpha against pingouin, which computed it until the analysis stopped summing
through BLAS; and those fixed-order sums against numpy's."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pingouin
import pytest
from statsmodels.stats.anova import AnovaRM

from shared_autonomy.analysis.anova import holm, interaction_anova, posthoc, rm_anova
from shared_autonomy.analysis.likert import alpha_and_ci
from shared_autonomy.analysis.numeric import covariance, product, quiet

SHAPES = [(3, 3), (3, 2), (5, 3), (10, 5), (24, 5), (7, 4)]


def table(n: int, k: int, seed: int) -> pd.DataFrame:
    """Participants × experiments: a participant effect, an experiment effect, skewed noise
    rounded to a grid (the override rates' ties)."""
    rng = np.random.default_rng(seed)
    values = (
        rng.normal(size=(n, 1)) + np.linspace(0.0, 1.0, k) + rng.gamma(1.5, size=(n, k))
    ).round(1)
    return pd.DataFrame(
        values,
        index=[f"P{i + 1:02d}" for i in range(n)],
        columns=[f"EXP-{j + 1}" for j in range(k)],
    )


def quiet_pingouin(function: str, **kwargs: object) -> pd.DataFrame:
    with quiet():
        return getattr(pingouin, function)(**kwargs)  # type: ignore[no-any-return]


def long(wide: pd.DataFrame) -> pd.DataFrame:
    return (
        wide.rename_axis("participant")
        .reset_index()
        .melt(id_vars="participant", var_name="experiment", value_name="value")
    )


@pytest.mark.parametrize(("n", "k"), SHAPES)
@pytest.mark.parametrize("seed", [0, 1])
def test_one_way_equals_pingouin(n: int, k: int, seed: int) -> None:
    wide = table(n, k, seed)
    result = rm_anova(wide)
    row = quiet_pingouin(
        "rm_anova", data=long(wide), dv="value", within="experiment", subject="participant",
        correction=True,
    ).iloc[0]  # fmt: skip
    assert result.testable
    assert (result.df1, result.df2) == (int(row["ddof1"]), int(row["ddof2"]))
    assert pytest.approx(row["F"], rel=1e-10) == result.F
    assert result.p == pytest.approx(row["p_unc"], rel=1e-10)
    assert result.eps == pytest.approx(row["eps"], rel=1e-10)
    # pingouin corrects from 3 levels on; with 2 the corrected p is the uncorrected one.
    assert result.p_gg == pytest.approx(row.get("p_GG_corr", row["p_unc"]), rel=1e-10)


@pytest.mark.parametrize(("n", "a", "b"), [(2, 2, 2), (6, 3, 2), (10, 5, 2), (24, 5, 3)])
def test_interaction_equals_pingouin(n: int, a: int, b: int) -> None:
    rng = np.random.default_rng(n * 100 + a * 10 + b)
    people = [f"P{i + 1:02d}" for i in range(n)]
    experiments = [f"EXP-{j + 1}" for j in range(a)]
    steps = [1, 5, 9][:b]
    rows = [
        {"participant": p, "experiment": e, "lh_step": s, "value": round(float(v), 2)}
        for p in people
        for j, e in enumerate(experiments)
        for s in steps
        for v in [rng.gamma(2.0) + 0.3 * j * s / 9]
    ]
    episodes = pd.DataFrame(rows)
    result = interaction_anova(episodes, "value", steps, experiments, people)
    row = quiet_pingouin(
        "rm_anova", data=episodes, dv="value", within=["experiment", "lh_step"],
        subject="participant",
    ).iloc[-1]  # fmt: skip
    assert result.testable
    assert (result.df1, result.df2) == (int(row["ddof1"]), int(row["ddof2"]))
    assert pytest.approx(row["F"], rel=1e-10) == result.F
    assert result.p == pytest.approx(row["p_unc"], rel=1e-10)
    assert result.p_gg == pytest.approx(row["p_GG_corr"], rel=1e-10)


@pytest.mark.parametrize(("n", "k"), SHAPES)
def test_paired_t_and_holm_equal_pingouin(n: int, k: int) -> None:
    wide = table(n, k, 7)
    pairs = [(f"EXP-{j}", f"EXP-{k}") for j in range(1, k)]
    tests = posthoc(wide, pairs, alpha=0.05)
    p_unc = []
    for a, b in pairs:
        reference = quiet_pingouin("ttest", x=wide[a], y=wide[b], paired=True).iloc[0]
        test = tests[f"{a} vs {b}"]
        assert test.t == pytest.approx(reference["T"], rel=1e-10)
        assert test.dof == reference["dof"]
        assert test.p_unc == pytest.approx(reference["p_val"], rel=1e-10)
        p_unc.append(test.p_unc)
    _, corrected = pingouin.multicomp(p_unc, method="holm")
    assert [tests[f"{a} vs {b}"].p_holm for a, b in pairs] == pytest.approx(corrected, rel=1e-12)
    for (a, b), p in zip(pairs, corrected, strict=True):
        assert tests[f"{a} vs {b}"].significant == (p < 0.05)


def test_holm_is_capped_at_one_and_monotone() -> None:
    assert holm([0.5, 0.6, 0.01]) == pytest.approx([1.0, 1.0, 0.03])
    assert holm([]) == []


@pytest.mark.parametrize(
    "values",
    [
        {"A": [0.1, 0.2, 0.7], "B": [0.4, 0.5, 1.0], "C": [0.3, 0.4, 0.9]},
        # pingouin's F here is about 1e16 (p = 0) from the rounding of its sums of squares.
        {"EXP-1": [1.9, 1.5], "EXP-2": [3.8, 3.4]},
    ],
)
def test_an_additive_table_has_no_error_variance(values: dict[str, list[float]]) -> None:
    # Each participant's values differ between the experiments by the same amounts.
    result = rm_anova(pd.DataFrame(values))
    assert not result.testable and result.F is None
    assert "no within-subject error variance" in result.note


@pytest.mark.parametrize("k", [3, 5])
def test_two_participants_are_tested(k: int) -> None:
    # With 3 experiments pingouin 0.7 divides by zero (in Mauchly's test, which the ANOVA
    # never needed).
    wide = table(2, k, 3)
    result = rm_anova(wide)
    reference = AnovaRM(long(wide), "value", "participant", within=["experiment"]).fit()
    row = reference.anova_table.loc["experiment"]
    assert result.testable and (result.df1, result.df2) == (k - 1, k - 1)
    assert pytest.approx(row["F Value"], rel=1e-10) == result.F
    assert result.p == pytest.approx(row["Pr > F"], rel=1e-10)


@pytest.mark.parametrize(("n", "k"), [(3, 2), (5, 3), (10, 5), (24, 7)])
@pytest.mark.parametrize("seed", [0, 1])
def test_cronbach_alpha_equals_pingouin(n: int, k: int, seed: int) -> None:
    # Likert items: a participant's leaning plus noise, on the 1..5 grid (ties, as answers).
    rng = np.random.default_rng(seed)
    items = np.clip(np.round(3 + rng.normal(size=(n, 1)) + rng.normal(size=(n, k))), 1, 5)
    alpha, ci = alpha_and_ci(items)
    with quiet():
        expected, expected_ci = pingouin.cronbach_alpha(data=pd.DataFrame(items))
    assert alpha == pytest.approx(expected, rel=1e-12)
    assert ci == pytest.approx(tuple(expected_ci), abs=1e-3)  # both rounded to 3 decimals


@pytest.mark.parametrize(("n", "k"), [(2, 2), (10, 5), (24, 15)])
def test_the_fixed_order_sums_equal_numpy(n: int, k: int) -> None:
    rng = np.random.default_rng(n * k)
    values, square = rng.normal(size=(n, k)), rng.normal(size=(k, k))
    assert np.allclose(covariance(values), np.cov(values, rowvar=False), rtol=1e-12, atol=0.0)
    assert np.allclose(product(values, square), values @ square, rtol=1e-12, atol=1e-15)
    # The order is the index order: each entry is the plain running sum of its terms.
    running = np.zeros((n, k))
    for j in range(k):
        running = running + values[:, j : j + 1] * square[j : j + 1, :]
    assert product(values, square).tobytes() == running.tobytes()
