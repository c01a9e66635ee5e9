"""The analysis statistics against reference software and hand-computed values.

Runs on the fixed synthetic study in tests/data/synthetic_study (made by
tests/data/make_synthetic_study.py). References: statsmodels ``AnovaRM`` for the ANOVAs,
scipy's paired t-test plus a Holm step-down written here for the post-hoc tests, and the
textbook formulas, worked by hand, for Cronbach's alpha, Cohen's d and the
Greenhouse–Geisser epsilon.
"""

from __future__ import annotations

import importlib.util
import itertools
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats as scipy_stats
from statsmodels.stats.anova import AnovaRM

from shared_autonomy.analysis import METRICS, AnalysisConfig, StudyData, compute_stats, load_study
from shared_autonomy.analysis.results import Exclusion, MetricResult, StudyStats
from shared_autonomy.errors import ConfigError

DATA = Path(__file__).resolve().parents[1] / "data"
STUDY = DATA / "synthetic_study"


@pytest.fixture(scope="module")
def study() -> StudyData:
    return load_study(STUDY)


@pytest.fixture(scope="module")
def stats(study: StudyData) -> StudyStats:
    return compute_stats(study, AnalysisConfig(lh_steps=(1, 9), pairs="paper"))


def statsmodels_anova(episodes: pd.DataFrame, lh_step: int, metric: str) -> tuple[float, float]:
    rows = episodes[episodes["lh_step"] == lh_step]
    fit = AnovaRM(rows, metric, "participant", within=["experiment"]).fit()
    table = fit.anova_table
    return float(table["F Value"].iloc[0]), float(table["Pr > F"].iloc[0])


def holm(p_values: list[float]) -> list[float]:
    """Holm's step-down: sort ascending, multiply the i-th smallest by (m − i), keep monotone."""
    m = len(p_values)
    order = sorted(range(m), key=lambda i: p_values[i])
    adjusted = [0.0] * m
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, (m - rank) * p_values[i])
        adjusted[i] = min(1.0, running)
    return adjusted


def test_holm_helper_on_a_hand_case() -> None:
    # 0.01·3 = 0.03; 0.03·2 = 0.06; 0.04·1 = 0.04 → raised to 0.06 to stay monotone.
    assert holm([0.04, 0.01, 0.03]) == pytest.approx([0.06, 0.03, 0.06])


@pytest.mark.parametrize("lh_step", [1, 9])
@pytest.mark.parametrize("metric", METRICS)
def test_anova_equals_statsmodels(
    study: StudyData, stats: StudyStats, lh_step: int, metric: str
) -> None:
    anova = stats.results[lh_step][metric].anova
    f_value, p = statsmodels_anova(study.episodes, lh_step, metric)
    assert anova.testable
    assert pytest.approx(f_value, rel=1e-9) == anova.F
    assert anova.p == pytest.approx(p, rel=1e-9)
    assert (anova.df1, anova.df2) == (4, 36)


@pytest.mark.parametrize("metric", METRICS)
def test_greenhouse_geisser_equals_hand_epsilon(
    study: StudyData, stats: StudyStats, metric: str
) -> None:
    rows = study.episodes[study.episodes["lh_step"] == 1]
    wide = rows.pivot(index="participant", columns="experiment", values=metric).to_numpy()
    k = wide.shape[1]
    covariance = np.cov(wide, rowvar=False)
    centre = np.eye(k) - np.ones((k, k)) / k
    double_centred = centre @ covariance @ centre
    epsilon = np.trace(double_centred) ** 2 / ((k - 1) * np.sum(double_centred**2))
    anova = stats.results[1][metric].anova
    assert anova.eps == pytest.approx(epsilon, rel=1e-9)
    p_gg = scipy_stats.f.sf(anova.F, epsilon * anova.df1, epsilon * anova.df2)
    assert anova.p_gg == pytest.approx(p_gg, rel=1e-9)


def check_posthoc(
    study: StudyData, entry: MetricResult, lh_step: int, metric: str, pairs: list
) -> None:
    rows = study.episodes[study.episodes["lh_step"] == lh_step]
    wide = rows.pivot(index="participant", columns="experiment", values=metric)
    p_unc = [scipy_stats.ttest_rel(wide[a], wide[b]).pvalue for a, b in pairs]
    for (a, b), p, p_holm in zip(pairs, p_unc, holm(p_unc), strict=True):
        test = entry.posthoc[f"{a} vs {b}"]
        assert test.p_unc == pytest.approx(p, rel=1e-9)
        assert test.p_holm == pytest.approx(p_holm, rel=1e-9)
        assert test.mean_a == pytest.approx(wide[a].mean())
        assert test.mean_b == pytest.approx(wide[b].mean())
        assert test.significant == (p_holm < 0.05)


def test_posthoc_equals_scipy_with_holm(study: StudyData, stats: StudyStats) -> None:
    checked = 0
    for lh_step, metric in itertools.product((1, 9), METRICS):
        entry = stats.results[lh_step][metric]
        if not entry.significant:
            assert entry.posthoc == {}
            continue
        pairs = [(e, "EXP-5") for e in ("EXP-1", "EXP-2", "EXP-3", "EXP-4")]
        assert list(entry.posthoc) == [f"{a} vs {b}" for a, b in pairs]
        check_posthoc(study, entry, lh_step, metric, pairs)
        checked += 1
    assert checked >= 6  # the synthetic study is significant in most cells


def test_posthoc_all_pairs_holm_across_ten(study: StudyData) -> None:
    result = compute_stats(study, AnalysisConfig(lh_steps=(1,), pairs="all"))
    entry = result.results[1]["satisfaction"]
    pairs = list(itertools.combinations(study.experiments, 2))
    assert len(entry.posthoc) == 10
    check_posthoc(study, entry, 1, "satisfaction", pairs)


def test_posthoc_skipped_when_anova_not_significant(stats: StudyStats) -> None:
    entry = stats.results[9]["episode_length"]
    assert entry.anova.p >= 0.05 and not entry.significant
    assert entry.posthoc == {}


def test_anova_gate_on_greenhouse_geisser(study: StudyData) -> None:
    result = compute_stats(study, AnalysisConfig(anova_gate="p_gg"))
    for step, metric in itertools.product((1, 9), METRICS):
        entry = result.results[step][metric]
        assert entry.significant == (entry.anova.p_gg < 0.05)


def small_questionnaire() -> pd.DataFrame:
    # Cronbach (EXP-1): items c1 = [2, 4, 5, 1], c2 = [3, 4, 6, 2], c3 = [3, 5, 6, 1].
    # Item variances (ddof 1): 10/3, 8.75/3, 14.75/3 → sum 33.5/3; totals [8, 13, 17, 4]:
    # variance 97/3. alpha = 3/2 · (1 − 33.5/97) = 95.25/97.
    exp1 = {"A": (2, 3, 3), "B": (4, 4, 5), "C": (5, 6, 6), "D": (1, 2, 1)}
    # Cohen's d (EXP-1 − EXP-2) on composites: EXP-1 = [8/3, 13/3, 17/3, 4/3],
    # EXP-2 = [2, 3, 4, 3]: means 3.5 and 3, variances 97/27 and 2/3 →
    # d = 0.5 / √((97/27 + 2/3) / 2).
    exp2 = {"A": (2, 2, 2), "B": (3, 3, 3), "C": (4, 4, 4), "D": (3, 3, 3)}
    rows = [
        {"participant": p, "experiment": e, "item": i + 1, "score": s}
        for e, answers in (("EXP-1", exp1), ("EXP-2", exp2))
        for p, scores in answers.items()
        for i, s in enumerate(scores)
    ]
    return pd.DataFrame(rows)


def small_episodes(participants: list[str]) -> pd.DataFrame:
    rows = [
        {"participant": p, "experiment": e, "lh_step": 1, "satisfaction": 0.5 + 0.1 * j + 0.01 * i,
         "override_rate": 0.1, "task_return": 0.05 * (i % 2) + 0.01 * j,
         "episode_length": 10 + i + j}
        for i, p in enumerate(participants)
        for j, e in enumerate(("EXP-1", "EXP-2"))
    ]  # fmt: skip
    return pd.DataFrame(rows)


def test_cronbach_alpha_and_cohen_d_by_hand() -> None:
    data = StudyData.from_frames(small_episodes(["A", "B", "C", "D"]), small_questionnaire())
    likert = compute_stats(data, AnalysisConfig(lh_steps=(1,))).likert
    assert likert is not None
    alpha = likert.cronbach_alpha["EXP-1"]
    assert alpha.alpha == pytest.approx(95.25 / 97, rel=1e-12)
    assert alpha.reliable is True and alpha.n == 4 and alpha.items == 3
    # EXP-2's three items are equal per participant (variance v each, total 9v): 3/2·(1 − 3/9).
    assert likert.cronbach_alpha["EXP-2"].alpha == pytest.approx(1.0)
    d = 0.5 / math.sqrt((97 / 27 + 2 / 3) / 2)
    assert likert.cohen_d["EXP-1"]["EXP-2"] == pytest.approx(d, rel=1e-12)
    assert likert.cohen_d["EXP-2"]["EXP-1"] == pytest.approx(-d, rel=1e-12)
    assert likert.cohen_d["EXP-1"]["EXP-1"] == 0.0
    assert likert.composite_means == pytest.approx({"EXP-1": 3.5, "EXP-2": 3.0})


def test_low_alpha_is_flagged_unreliable() -> None:
    answers = small_questionnaire()
    # Make item 3 of EXP-1 run against the other two: reliability drops below 0.7.
    flip = (answers["experiment"] == "EXP-1") & (answers["item"] == 3)
    answers.loc[flip, "score"] = 8 - answers.loc[flip, "score"]
    data = StudyData.from_frames(small_episodes(["A", "B", "C", "D"]), answers)
    likert = compute_stats(data, AnalysisConfig(lh_steps=(1,))).likert
    assert likert is not None
    alpha = likert.cronbach_alpha
    assert alpha["EXP-1"].alpha < 0.7 and alpha["EXP-1"].reliable is False


def test_missing_participant_is_reported_and_left_out(study: StudyData) -> None:
    episodes = study.episodes
    drop = (episodes["participant"] == "P03") & (episodes["experiment"] == "EXP-2")
    drop &= episodes["lh_step"] == 1
    data = StudyData.from_frames(
        episodes[~drop], study.questionnaire, experiments=study.experiments
    )
    result = compute_stats(data)
    entry = result.results[1]["satisfaction"]
    assert entry.n == 9 and "P03" not in entry.participants
    assert entry.excluded == (Exclusion("P03", ("EXP-2",)),)
    message = "LH step 1, satisfaction: participant P03 left out (no value for EXP-2)"
    assert any(m.startswith(message) and "the other 9" in m for m in result.messages)
    rest = episodes[episodes["participant"] != "P03"]
    f_value, p = statsmodels_anova(rest, 1, "satisfaction")
    assert pytest.approx(f_value, rel=1e-9) == entry.anova.F
    assert entry.anova.p == pytest.approx(p, rel=1e-9)
    assert result.results[9]["satisfaction"].n == 10
    assert result.interaction["satisfaction"].n == 9


def test_experiment_without_data_at_a_step_is_left_out(study: StudyData, tmp_path: Path) -> None:
    episodes = study.episodes
    keep = ~((episodes["experiment"] == "EXP-3") & (episodes["lh_step"] == 9))
    data = StudyData.from_frames(episodes[keep], study.questionnaire)
    result = compute_stats(data)
    entry = result.results[9]["satisfaction"]
    assert entry.experiments == ("EXP-1", "EXP-2", "EXP-4", "EXP-5") and entry.n == 10
    assert entry.excluded == () and entry.means["EXP-3"] is None
    assert any("LH step 9, satisfaction: no values for EXP-3" in m for m in result.messages)
    f_value, p = statsmodels_anova(episodes[keep], 9, "satisfaction")
    assert pytest.approx(f_value, rel=1e-9) == entry.anova.F
    assert entry.anova.p == pytest.approx(p, rel=1e-9)
    assert "EXP-3 vs EXP-5" not in entry.posthoc
    assert result.results[1]["satisfaction"].experiments == study.experiments
    assert result.interaction["satisfaction"].df1 == 3


def test_nan_metric_counts_as_missing(study: StudyData) -> None:
    episodes = study.episodes.copy()
    episodes.loc[(episodes["participant"] == "P07") & (episodes["lh_step"] == 9), "task_return"] = (
        np.nan
    )
    result = compute_stats(StudyData.from_frames(episodes, study.questionnaire))
    assert result.results[9]["task_return"].n == 9
    assert result.results[9]["satisfaction"].n == 10


def test_constant_metric_is_not_testable(study: StudyData) -> None:
    episodes = study.episodes.copy()
    episodes["override_rate"] = 0.0
    result = compute_stats(StudyData.from_frames(episodes, study.questionnaire))
    for step in (1, 9):
        entry = result.results[step]["override_rate"]
        assert not entry.anova.testable and not entry.significant
        assert entry.anova.F is None and "constant" in entry.anova.note
    assert not result.interaction["override_rate"].testable
    assert any("override_rate: not testable" in m for m in result.messages)


def test_pair_without_variance_is_not_testable(study: StudyData) -> None:
    episodes = study.episodes.copy()
    ref = episodes[(episodes["experiment"] == "EXP-5") & (episodes["lh_step"] == 1)]
    other = (episodes["experiment"] == "EXP-4") & (episodes["lh_step"] == 1)
    episodes.loc[other, "satisfaction"] = ref["satisfaction"].to_numpy() - 0.25
    data = StudyData.from_frames(episodes, study.questionnaire)
    entry = compute_stats(data).results[1]["satisfaction"]
    pair = entry.posthoc["EXP-4 vs EXP-5"]
    assert not pair.testable and pair.p_holm is None and "no variance" in pair.note
    # Holm then runs over the three testable pairs only.
    check_posthoc(data, entry, 1, "satisfaction", [(f"EXP-{k}", "EXP-5") for k in (1, 2, 3)])


def test_interaction_equals_statsmodels(study: StudyData, stats: StudyStats) -> None:
    rows = study.episodes[study.episodes["lh_step"].isin([1, 9])]
    for metric in METRICS:
        table = AnovaRM(rows, metric, "participant", within=["experiment", "lh_step"]).fit()
        row = table.anova_table.loc["experiment:lh_step"]
        entry = stats.interaction[metric]
        assert pytest.approx(row["F Value"], rel=1e-9) == entry.F
        assert entry.p == pytest.approx(row["Pr > F"], rel=1e-9)
        assert (entry.df1, entry.df2) == (4, 36)


def test_missing_lh_step_is_skipped_with_a_message(study: StudyData) -> None:
    result = compute_stats(study, AnalysisConfig(lh_steps=(1, 12)))
    assert list(result.results) == [1]
    assert any("LH step 12 has no episodes" in m for m in result.messages)


def test_no_questionnaire_gives_no_likert(study: StudyData) -> None:
    result = compute_stats(StudyData.from_frames(study.episodes))
    assert result.likert is None
    assert any("no questionnaire answers" in m for m in result.messages)


@pytest.mark.parametrize(
    "kwargs", [{"pairs": "some"}, {"alpha": 1.5}, {"lh_steps": ()}, {"anova_gate": "q"}]
)
def test_settings_are_checked(kwargs: dict) -> None:
    with pytest.raises(ConfigError):
        AnalysisConfig(**kwargs)


def test_synthetic_study_is_reproducible(tmp_path: Path) -> None:
    spec = importlib.util.spec_from_file_location("make_study", DATA / "make_synthetic_study.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    module.make(tmp_path)
    for name in ("episodes.csv", "questionnaire.csv", "steps.csv", "study.json"):
        assert (tmp_path / name).read_bytes() == (STUDY / name).read_bytes(), name
