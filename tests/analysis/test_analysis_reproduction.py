"""The reproduction score: the 32 cells of Tables 4/5 and the hypotheses by the paper's criteria."""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import pandas as pd
import pytest

from shared_autonomy.analysis import (
    METRICS,
    AnalysisConfig,
    StudyData,
    StudyStats,
    analyze,
    load_study,
    stats_json,
)
from shared_autonomy.analysis.reference import PAPER_CONCLUSIONS, PAPER_MEANS, PAPER_VERDICTS
from shared_autonomy.analysis.reproduction import (
    OTHERS,
    WORSE,
    Reproduction,
    ReproductionUnavailable,
    as_json,
    paper_criteria,
    paper_grid,
    reproduce,
)
from shared_autonomy.analysis.results import AnovaResult, MetricResult, PairTest
from shared_autonomy.analysis.stats import HIGHER_IS_BETTER, pair_key

STUDY = Path(__file__).resolve().parents[1] / "data" / "synthetic_study"
EXPERIMENTS = ["EXP-1", "EXP-2", "EXP-3", "EXP-4", "EXP-5"]
PAPER_S = sum(v == "S" for row in PAPER_VERDICTS.values() for v in row.values())


def _entry(metric: str, verdicts: dict[str, str], anova: bool | None) -> MetricResult:
    """One metric at one LH step whose pairs come out as ``verdicts`` (S, worse or NS)."""
    means: dict[str, float | None] = {"EXP-5": 0.5}
    posthoc = {}
    for other in OTHERS:
        verdict = verdicts.get(other, "NS")
        reference_better = verdict != WORSE
        mean = 0.4 if reference_better == HIGHER_IS_BETTER[metric] else 0.6
        means[other] = mean
        significant = verdict in ("S", WORSE)
        posthoc[pair_key(other, "EXP-5")] = PairTest(
            a=other, b="EXP-5", mean_a=mean, mean_b=0.5, t=None, dof=9, p_unc=None,
            p_holm=0.01 if significant else 0.4, significant=significant, testable=True,
        )  # fmt: skip
    significant = any(v in ("S", WORSE) for v in verdicts.values()) if anova is None else anova
    return MetricResult(
        n=10,
        participants=(),
        experiments=tuple(EXPERIMENTS),
        excluded=(),
        means=means,
        anova=AnovaResult(None, 4, 36, None, None, None, 10, True),
        significant=significant,
        posthoc=posthoc if significant else {},
    )


def hand_stats(
    grid: dict[tuple[int, str, str], str],
    steps: tuple[int, ...] = (1, 9),
    experiments: Sequence[str] = EXPERIMENTS,
    reference: str = "EXP-5",
    **settings: Any,
) -> StudyStats:
    """Statistics with just what the reproduction reads, its cells set by ``grid``."""
    results = {
        step: {
            metric: _entry(
                metric, {e: grid.get((step, metric, e), "NS") for e in OTHERS}, anova=None
            )
            for metric in METRICS
        }
        for step in steps
    }
    return StudyStats(
        source="",
        settings=AnalysisConfig(**settings),
        lh_steps=steps,
        reference=reference,
        experiments=tuple(experiments),
        participants=(),
        results=results,
        interaction={},
        likert=None,
        messages=(),
    )


def _result(stats: StudyStats) -> Reproduction:
    result = reproduce(stats)
    assert isinstance(result, Reproduction)
    return result


def test_the_paper_s_own_verdicts_agree_on_all_32_and_give_its_conclusions() -> None:
    grid = {k: ("NS" if v == "–" else v) for k, v in paper_grid().items()}
    result = _result(hand_stats(grid))
    assert len(result.cells) == 32 and result.agree == 32
    assert {n: v.verdict for n, v in result.hypotheses.items()} == PAPER_CONCLUSIONS
    assert result.hypotheses["H1b"].detail == {
        "EXP-1": True, "EXP-2": True, "EXP-3": True, "EXP-4": False
    }  # fmt: skip
    assert result.notes == ()


def test_the_criteria_on_the_paper_s_table_are_the_paper_s_conclusions() -> None:
    verdicts = paper_criteria(paper_grid())
    assert {name: v.verdict for name, v in verdicts.items()} == PAPER_CONCLUSIONS
    assert verdicts["H2"].detail == {
        "satisfaction": True, "override_rate": False, "task_return": True, "episode_length": False
    }  # fmt: skip


def test_nothing_significant_agrees_only_where_the_paper_found_nothing() -> None:
    result = _result(hand_stats({}))
    assert PAPER_S == 17
    assert result.agree == 32 - PAPER_S
    assert {n: v.verdict for n, v in result.hypotheses.items()} == {
        "H1a": "not supported", "H1b": "not supported", "H2": "not supported"
    }  # fmt: skip


def test_significant_with_exp5_worse_is_not_an_s() -> None:
    grid = {key: WORSE for key in paper_grid()}
    result = _result(hand_stats(grid))
    assert {c.ours for c in result.cells} == {"S (EXP-5 worse)"}
    assert result.agree == 32 - PAPER_S
    assert result.hypotheses["H1a"].verdict == "not supported"
    assert result.hypotheses["H1b"].verdict == "not supported"
    # Every pair differs (the wrong way) on every metric: nothing separates the pairs.
    assert result.hypotheses["H2"].verdict == "not supported"


def test_a_post_hoc_s_without_a_significant_anova_is_ns() -> None:
    stats = hand_stats({})
    entry = _entry("satisfaction", {e: "S" for e in OTHERS}, anova=False)
    posthoc = _entry("satisfaction", {e: "S" for e in OTHERS}, anova=True).posthoc
    results = {step: dict(metrics) for step, metrics in stats.results.items()}
    results[1]["satisfaction"] = replace(entry, posthoc=posthoc)
    stats = replace(stats, results=results)
    cells = [c for c in _result(stats).cells if (c.lh_step, c.metric) == (1, "satisfaction")]
    assert [c.ours for c in cells] == ["NS"] * 4 and not any(c.agree for c in cells)


def test_h1a_partial_and_h1a_on_satisfaction_alone() -> None:
    grid = {(1, "satisfaction", e): "S" for e in OTHERS}
    h1a = _result(hand_stats(grid)).hypotheses["H1a"]
    assert h1a.verdict == "partially supported"
    assert h1a.detail == {"satisfaction": True, "override_rate": False, "task_return": False}


def test_one_count_by_hand() -> None:
    # The paper's table with two cells flipped: LH 1 episode length EXP-1 (NS → S) and
    # LH 9 satisfaction EXP-2 (S → NS): 30 agree.
    grid = {k: ("NS" if v == "–" else v) for k, v in paper_grid().items()}
    grid[(1, "episode_length", "EXP-1")] = "S"
    grid[(9, "satisfaction", "EXP-2")] = "NS"
    result = _result(hand_stats(grid))
    assert result.agree == 30
    assert [(c.lh_step, c.metric, c.pair) for c in result.cells if not c.agree] == [
        (1, "episode_length", "EXP-1 vs EXP-5"),
        (9, "satisfaction", "EXP-2 vs EXP-5"),
    ]


@pytest.mark.parametrize(
    ("stats", "reason"),
    [
        (hand_stats({}, experiments=EXPERIMENTS[1:]), "lacks EXP-1"),
        (hand_stats({}, steps=(1,)), "LH step(s) 9 were not analysed"),
        (hand_stats({}, reference="EXP-4"), "reference experiment is EXP-4"),
    ],
)
def test_unavailable_says_why(stats: StudyStats, reason: str) -> None:
    result = reproduce(stats)
    assert isinstance(result, ReproductionUnavailable) and reason in result.reason
    assert as_json(result) == {"available": False, "reason": result.reason}


def test_settings_unlike_the_paper_s_are_noted() -> None:
    result = _result(hand_stats({}, alpha=0.01, pairs="all"))
    assert len(result.notes) == 2 and "0.01" in result.notes[0]


def test_the_synthetic_study_in_stats_json_tables_and_report(tmp_path: Path) -> None:
    analysis = analyze(load_study(STUDY), tmp_path)
    on_disk = json.loads((tmp_path / "stats.json").read_text())["reproduction"]
    assert on_disk == stats_json(analysis)["reproduction"]
    assert isinstance(analysis.reproduction, Reproduction)
    assert analysis.reproduction.agree == on_disk["agree"]
    assert on_disk["available"] and on_disk["cells"] == len(on_disk["per_cell"]) == 32
    assert on_disk["agree"] == sum(c["agree"] for c in on_disk["per_cell"])
    # The generator makes EXP-1/EXP-2 episodes longer than EXP-5's at LH step 1 (the paper:
    # NS) and EXP-2 overrides more at LH step 9 (the paper: ANOVA NS); the rest agree.
    cells = on_disk["per_cell"]
    assert [(c["lh_step"], c["metric"], c["pair"]) for c in cells if not c["agree"]] == [
        (1, "episode_length", "EXP-1 vs EXP-5"),
        (1, "episode_length", "EXP-2 vs EXP-5"),
        (9, "override_rate", "EXP-2 vs EXP-5"),
    ]  # fmt: skip
    first = on_disk["per_cell"][0]
    assert set(first) >= {"lh_step", "metric", "pair", "paper", "ours", "agree", "paper_means"}
    assert first["paper_means"] == list(PAPER_MEANS[("first", "satisfaction")]["EXP-1"])
    means = analysis.stats.results[1]["satisfaction"].means
    assert first["our_means"] == [means["EXP-1"], means["EXP-5"]]
    assert on_disk["hypotheses"]["H1a"]["verdict"] == "supported"
    assert on_disk["hypotheses"]["H1a"]["detail"]["satisfaction"] is True
    assert "reproduction.csv" in analysis.files
    assert len(pd.read_csv(tmp_path / "reproduction.csv")) == 32
    assert "## Reproduction of the paper" in (tmp_path / "tables.md").read_text()
    page = (tmp_path / "report.html").read_text()
    assert "Reproduction of the paper" in page and "29 of 32 cells" in page


def test_a_study_of_two_experiments_says_why_in_every_output(tmp_path: Path) -> None:
    episodes = load_study(STUDY).episodes
    two = episodes[episodes["experiment"].isin(["EXP-1", "EXP-5"])]
    analysis = analyze(StudyData.from_frames(two), tmp_path)
    assert isinstance(analysis.reproduction, ReproductionUnavailable)
    assert "EXP-2" in analysis.reproduction.reason
    assert stats_json(analysis)["reproduction"]["available"] is False
    assert "reproduction.csv" not in analysis.files
    assert "Not available" in (tmp_path / "report.html").read_text()
