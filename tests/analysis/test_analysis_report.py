"""``analyze``: the files it writes, stats.json's shape, tables.md, the report page, verdicts."""

from __future__ import annotations

import base64
import json
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from shared_autonomy.analysis import (
    METRICS,
    Analysis,
    AnalysisConfig,
    StudyData,
    analyze,
    compute_stats,
    load_study,
    stats_json,
)
from shared_autonomy.analysis.hypotheses import assess
from shared_autonomy.errors import ConfigError

STUDY = Path(__file__).resolve().parents[1] / "data" / "synthetic_study"
PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Analysis]:
    out = tmp_path_factory.mktemp("analysis")
    return out, analyze(load_study(STUDY), out, lh_steps=(1, 9), pairs="paper")


class PageParser(HTMLParser):
    """Collects images, resource references, scripts and text of a page."""

    def __init__(self) -> None:
        super().__init__()
        self.images: list[dict[str, str | None]] = []
        self.references: list[str] = []
        self.tags: list[str] = []
        self.text: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.tags.append(tag)
        values = dict(attrs)
        if tag == "img":
            self.images.append(values)
        for name in ("src", "href", "srcset", "poster", "data"):
            if values.get(name):
                self.references.append(str(values[name]))

    def handle_data(self, data: str) -> None:
        self.text.append(data)


def test_writes_every_listed_file(run: tuple[Path, Analysis]) -> None:
    out, analysis = run
    expected = {
        "stats.json", "tables.md", "report.html", "anova.csv", "posthoc.csv",
        "table_lh_step_1.csv", "table_lh_step_9.csv", "interaction.csv", "metric_summary.csv",
        "reference_comparison.csv", "cronbach_alpha.csv", "cohen_d.csv", "likert_summary.csv",
        "reproduction.csv",
        "shft_step.png", "cohen_d.png", "likert_items.png",
        *(f"{m}_by_lh_step.png" for m in METRICS),
    }  # fmt: skip
    assert set(analysis.files) == expected
    assert {p.name for p in out.iterdir()} == expected
    for name in expected:
        if name.endswith(".png"):
            assert (out / name).read_bytes().startswith(PNG)


def test_stats_json_shape(run: tuple[Path, Analysis]) -> None:
    out, analysis = run
    on_disk = json.loads((out / "stats.json").read_text())
    assert on_disk == stats_json(analysis)
    for step in ("1", "9"):
        for metric in METRICS:
            entry = on_disk["results"][step][metric]
            assert set(entry["anova"]) >= {"F", "df1", "df2", "p", "p_gg"}
            for key, test in entry["posthoc"].items():
                assert key in {f"EXP-{k} vs EXP-5" for k in range(1, 5)}
                assert set(test) >= {"p_holm", "mean_a", "mean_b"}
    assert set(on_disk["hypotheses"]) == {"H1a", "H1b", "H2"}
    assert on_disk["likert"]["threshold"] == 0.7
    assert set(on_disk["likert"]["cronbach_alpha"]) == {f"EXP-{k}" for k in range(1, 6)}


def test_tables_md_follows_the_stats(run: tuple[Path, Analysis]) -> None:
    out, analysis = run
    stats = analysis.stats
    text = (out / "tables.md").read_text()
    assert "## LH step 1 (paper Table 4)" in text and "## LH step 9 (paper Table 5)" in text
    table = pd.read_csv(out / "table_lh_step_9.csv").set_index("metric")
    for metric, label in (("satisfaction", "User satisfaction"), ("task_return", "Task return")):
        entry = stats.results[9][metric]
        for key, test in entry.posthoc.items():
            cell = table.loc[label, key]
            if test.significant:
                assert cell.endswith(f"({test.mean_a:.3f}, {test.mean_b:.3f})")
            else:
                assert cell == "NS"
    # Episode length at LH step 9 is not significant in this data: no post-hoc, "-" cells.
    assert not stats.results[9]["episode_length"].significant
    assert set(table.loc["Episode length"]) == {"-"}


def test_report_is_self_contained_and_embeds_every_figure(run: tuple[Path, Analysis]) -> None:
    out, analysis = run
    page = PageParser()
    page.feed((out / "report.html").read_text(encoding="utf-8"))
    page.close()
    pngs = sorted(p for p in out.iterdir() if p.suffix == ".png")
    assert len(page.images) == len(pngs) == 7
    embedded = {}
    for image in page.images:
        src = str(image["src"])
        assert src.startswith("data:image/png;base64,")
        embedded[image["data-file"]] = base64.b64decode(src.split(",", 1)[1])
    assert embedded == {p.name: p.read_bytes() for p in pngs}
    assert all(r.startswith(("data:", "#")) for r in page.references)
    assert "script" not in page.tags and "link" not in page.tags
    text = " ".join(page.text)
    for name, entry in analysis.hypotheses.items():
        assert name in text and entry.verdict in text
        assert entry.evidence[0] in text
    assert "(0.423, 0.778)" in text  # the paper's Table 4 mean, beside ours
    assert "synthetic" in text


def test_figure_9_is_skipped_with_a_note_without_shft_steps(tmp_path: Path) -> None:
    data = load_study(STUDY)
    steps = data.steps.assign(source="autonomy")
    analysis = analyze(
        StudyData.from_frames(data.episodes, data.questionnaire, steps), tmp_path, lh_steps=(1,)
    )
    assert "shft_step.png" not in analysis.files and not (tmp_path / "shft_step.png").exists()
    assert any(m.startswith("Figure 9 skipped") for m in analysis.stats.messages)
    assert "Figure 9 skipped" in (tmp_path / "report.html").read_text()


def test_experiment_without_data_shows_no_data_cells(tmp_path: Path) -> None:
    data = load_study(STUDY / "episodes.csv")
    episodes = data.episodes
    keep = ~((episodes["experiment"] == "EXP-3") & (episodes["lh_step"] == 9))
    analysis = analyze(StudyData.from_frames(episodes[keep]), tmp_path)
    assert analysis.stats.results[9]["satisfaction"].significant
    table = pd.read_csv(tmp_path / "table_lh_step_9.csv").set_index("metric")
    assert table.loc["User satisfaction", "EXP-3 vs EXP-5"] == "no data"
    assert table.loc["User satisfaction", "EXP-2 vs EXP-5"] != "no data"


def test_episode_csv_only_still_reports(tmp_path: Path) -> None:
    analysis = analyze(load_study(STUDY / "episodes.csv"), tmp_path)
    assert analysis.stats.likert is None
    assert sorted(p.name for p in tmp_path.glob("*.png")) == sorted(
        f"{m}_by_lh_step.png" for m in METRICS
    )
    assert "No questionnaire answers" in (tmp_path / "report.html").read_text()


def test_per_length_rates_are_analysed_beside_the_four_metrics(tmp_path: Path) -> None:
    episodes = load_study(STUDY / "episodes.csv").episodes
    # As if every third action were the person's own: per length = per shown × 2/3.
    episodes = episodes.assign(
        satisfaction_per_length=episodes["satisfaction"] * 2 / 3,
        override_rate_per_length=episodes["override_rate"] * 2 / 3,
    )
    data = StudyData.from_frames(episodes)
    assert data.metrics == (*METRICS, "satisfaction_per_length", "override_rate_per_length")
    stats = analyze(data, tmp_path).stats
    for step in (1, 9):
        literal = stats.results[step]["satisfaction_per_length"].means
        ours = stats.results[step]["satisfaction"].means
        assert literal == pytest.approx({e: 2 / 3 * v for e, v in ours.items()})
    summary = pd.read_csv(tmp_path / "metric_summary.csv")
    assert set(summary["metric"]) == {
        *METRICS,
        "satisfaction_per_length",
        "override_rate_per_length",
    }
    table = pd.read_csv(tmp_path / "table_lh_step_1.csv")
    assert list(table["metric"]) == [
        "User satisfaction", "User overrides", "Task return", "Episode length"
    ]  # fmt: skip
    assert (
        "## The paper's literal rates, per episode length" in (tmp_path / "tables.md").read_text()
    )
    assert "User satisfaction per episode length" in (tmp_path / "report.html").read_text()


def effect_study(sign: float, seed: int = 3) -> StudyData:
    """Three experiments; the reference R is ``sign`` × clearly better than A and B on all."""
    rng = np.random.default_rng(seed)
    rows = []
    for p in range(8):
        offset = rng.normal(0, 0.02)
        for e in ("A", "B", "R"):
            for step in (1, 9):
                lift = sign * (1.0 if e == "R" else 0.0)
                rows.append(
                    {
                        "participant": f"P{p}", "experiment": e, "lh_step": step,
                        "satisfaction": 0.5 + 0.2 * lift + offset + rng.normal(0, 0.02),
                        "override_rate": 0.1 - 0.05 * lift + offset / 4 + rng.normal(0, 0.005),
                        "task_return": 0.05 + 0.02 * lift + rng.normal(0, 0.002),
                        "episode_length": 15 - 3 * lift + rng.normal(0, 0.3),
                    }
                )  # fmt: skip
    return StudyData.from_frames(pd.DataFrame(rows))


def test_verdicts_when_the_reference_is_clearly_better() -> None:
    verdicts = assess(compute_stats(effect_study(+1.0)))
    assert verdicts["H1a"].verdict == "supported"
    assert verdicts["H1b"].verdict == "supported"
    assert verdicts["H2"].verdict == "supported"  # the experiments differ at LH step 9


def test_verdicts_when_the_reference_is_clearly_worse() -> None:
    verdicts = assess(compute_stats(effect_study(-1.0)))
    assert verdicts["H1a"].verdict == "not supported"
    assert verdicts["H1b"].verdict == "not supported"
    assert "significantly worse than" in verdicts["H1b"].evidence[0]


def null_study() -> StudyData:
    """Within-subject variation, but every experiment has exactly the same mean (a Latin square)."""
    shifts = (-1.0, 0.0, 1.0)
    rows = []
    for p in range(9):
        for j, e in enumerate(("A", "B", "R")):
            for step in (1, 9):
                shift = shifts[(p + j + step) % 3] + shifts[p % 3] / 2
                rows.append(
                    {
                        "participant": f"P{p}", "experiment": e, "lh_step": step,
                        "satisfaction": 0.5 + 0.05 * shift, "override_rate": 0.1 + 0.01 * shift,
                        "task_return": 0.05 + 0.005 * shift, "episode_length": 15 + shift,
                    }
                )  # fmt: skip
    return StudyData.from_frames(pd.DataFrame(rows))


def test_verdicts_without_any_difference() -> None:
    stats = compute_stats(null_study())
    assert all(
        pytest.approx(0.0, abs=1e-12) == stats.results[s][m].anova.F
        for s in (1, 9)
        for m in METRICS
    )
    assert not any(stats.results[s][m].significant for s in (1, 9) for m in METRICS)
    verdicts = assess(stats)
    assert verdicts["H1a"].verdict == "not supported"
    assert verdicts["H1b"].verdict == "supported"  # nothing is degraded
    assert verdicts["H2"].verdict == "not supported"


def test_the_order_of_the_lh_steps_does_not_change_the_verdicts() -> None:
    """H1a is judged at the earliest step, H1b and H2 at the latest, in whatever order the
    steps are given (``--lh-steps 9,1`` judged H1a at step 9); a step named twice is refused."""
    forward = assess(compute_stats(effect_study(+1.0), AnalysisConfig(lh_steps=(1, 9))))
    backward = assess(compute_stats(effect_study(+1.0), AnalysisConfig(lh_steps=(9, 1))))
    assert backward == forward
    assert forward["H1a"].lh_step == 1 and forward["H1b"].lh_step == forward["H2"].lh_step == 9
    with pytest.raises(ConfigError, match=r"lh_steps=\(1, 1\) names an LH step twice"):
        AnalysisConfig(lh_steps=(1, 1))


def test_a_reference_without_values_tests_nothing_about_it() -> None:
    """An interrupted study's export lists every planned experiment; with no episodes of the
    reference, H1a and H1b were judged ("EXP-5 is significantly worse than no experiment")."""
    data = effect_study(+1.0)
    kept = data.episodes[data.episodes["experiment"] != "R"]
    stats = compute_stats(StudyData.from_frames(kept, experiments=("A", "B", "R")))
    verdicts = assess(stats)
    assert verdicts["H1a"].verdict == verdicts["H1b"].verdict == "not testable"
    assert any("R has no values at LH step 1" in e for e in verdicts["H1a"].evidence)


def test_h2_says_when_the_anova_differs_but_no_pair_survives_holm() -> None:
    rng = np.random.default_rng(1)
    rows = []
    for p in range(8):
        for step in (1, 9):
            base = rng.normal()
            for e, shift in (("EXP-1", -0.3), ("EXP-2", 0.3), ("EXP-5", 0.0)):
                rows.append(
                    {
                        "participant": f"P{p}", "experiment": e, "lh_step": step,
                        "satisfaction": base + shift + rng.normal() * 0.35, "override_rate": 0.0,
                        "task_return": 1.0, "episode_length": 20.0,
                    }
                )  # fmt: skip
    stats = compute_stats(StudyData.from_frames(pd.DataFrame(rows)))
    entry = stats.results[9]["satisfaction"]
    assert entry.significant and not any(t.significant for t in entry.posthoc.values())
    h2 = assess(stats)["H2"]
    assert h2.verdict == "not supported"
    assert any("the ANOVA differs" in e and "after Holm correction" in e for e in h2.evidence)
    assert not any(e.startswith("No metric differs") for e in h2.evidence)


def test_a_rerun_into_the_folder_leaves_only_its_own_files(tmp_path: Path) -> None:
    """The Likert tables of an earlier run with a questionnaire stayed beside a later run's
    stats.json without one; files no stats.json listed are left alone."""
    study = load_study(STUDY)
    first = analyze(study, tmp_path, lh_steps=(1, 9))
    assert "cronbach_alpha.csv" in first.files
    (tmp_path / "notes.txt").write_text("mine")
    bare = StudyData.from_frames(study.episodes)
    second = analyze(bare, tmp_path, lh_steps=(1,))
    on_disk = {p.name for p in tmp_path.iterdir()}
    assert on_disk == {*second.files, "notes.txt"}
    assert "cronbach_alpha.csv" not in on_disk and "table_lh_step_9.csv" not in on_disk


def test_a_folder_where_a_file_goes_is_refused_before_anything_moves(tmp_path: Path) -> None:
    study = load_study(STUDY)
    analyze(study, tmp_path, lh_steps=(1, 9))
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()}
    (tmp_path / "report.html").unlink()
    (tmp_path / "report.html").mkdir()
    del before["report.html"]
    with pytest.raises(ConfigError, match=r"holds a folder named 'report\.html'"):
        analyze(StudyData.from_frames(study.episodes), tmp_path, lh_steps=(1,))
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()} == before
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".analysis-partial")]


def test_empty_test_tables_keep_their_header(tmp_path: Path) -> None:
    """posthoc.csv had no header at all when no ANOVA was significant (pandas could not read
    it); an ANOVA of one participant has no degrees of freedom, not (2, -2)."""
    one = effect_study(+1.0).episodes.query("participant == 'P0'")
    analysis = analyze(StudyData.from_frames(one), tmp_path, lh_steps=(1,))
    posthoc = pd.read_csv(tmp_path / "posthoc.csv")
    assert posthoc.empty and list(posthoc.columns[:4]) == ["lh_step", "metric", "pair", "a"]
    anova = pd.read_csv(tmp_path / "anova.csv")
    assert anova["df1"].isna().all() and anova["df2"].isna().all()
    assert analysis.stats.results[1]["satisfaction"].anova.df2 is None


def test_one_lh_step_leaves_h1b_untestable() -> None:
    one = assess(compute_stats(effect_study(+1.0), AnalysisConfig(lh_steps=(1,))))
    assert one["H1a"].verdict == "supported"
    assert one["H1b"].verdict == "not testable"


def chromium_console(page: Path) -> tuple[str, list[str]]:
    """The DOM headless Chromium builds from ``page`` and the console lines it logs."""
    binary = shutil.which("chromium") or shutil.which("chromium-browser")
    assert binary is not None
    result = subprocess.run(
        [binary, "--headless", "--no-sandbox", "--disable-gpu", "--enable-logging=stderr",
         "--v=0", "--dump-dom", page.resolve().as_uri()],
        capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip
    return result.stdout, [line for line in result.stderr.splitlines() if ":CONSOLE" in line]


@pytest.mark.skipif(
    shutil.which("chromium") is None and shutil.which("chromium-browser") is None,
    reason="headless Chromium is not installed (the console issue adds it to `make test`)",
)
def test_report_opens_in_headless_chromium_without_console_messages(
    run: tuple[Path, Analysis], tmp_path: Path
) -> None:
    broken = tmp_path / "broken.html"
    broken.write_text('<html><body><script>console.error("boom")</script></body></html>')
    _, lines = chromium_console(broken)
    assert any('"boom"' in line for line in lines)  # the harness does see console output
    out, _ = run
    dom, lines = chromium_console(out / "report.html")
    assert lines == []
    assert dom.count("<img ") == 7 and "Hypotheses: what the data say" in dom


def test_the_papers_lh_9_figures_beside_an_earlier_last_step_say_so() -> None:
    """With LH steps 1 and 5 analysed, step 5 plays Table 5's role; the paper's figures there
    are its LH 9's, and the table says so instead of labelling them step 5's."""
    from shared_autonomy.analysis.tables import reference_table

    rng = np.random.default_rng(0)
    rows = [
        {
            "participant": f"P{p}", "experiment": f"EXP-{e}", "lh_step": step,
            "satisfaction": rng.uniform(0.3, 0.9), "override_rate": rng.uniform(0, 0.1),
            "task_return": rng.uniform(2, 4), "episode_length": rng.uniform(20, 40),
        }
        for p in range(4) for e in range(1, 6) for step in (1, 5)
    ]  # fmt: skip
    stats = compute_stats(StudyData.from_frames(pd.DataFrame(rows)), AnalysisConfig((1, 5)))
    steps = set(reference_table(stats)["LH step"])
    assert steps == {"1", "5 (paper: 9)"}


def test_answers_of_real_and_simulated_people_are_not_called_synthetic() -> None:
    """A database holding both kinds labelled every answer synthetic (any one was) and pooled
    them silently; a mix is now not "synthetic", and a message says the tests pool both."""
    study = effect_study(+1.0)
    rows = [
        {"participant": f"P{p}", "experiment": e, "item": str(i), "score": 4 + (p + i) % 3,
         "synthetic": p < 4}
        for p in range(8) for e in ("A", "B", "R") for i in range(1, 6)
    ]  # fmt: skip
    mixed = StudyData.from_frames(study.episodes, pd.DataFrame(rows))
    stats = compute_stats(mixed)
    assert stats.likert is not None and stats.likert.synthetic is False
    assert any("mixes 60 synthetic answers" in m and "60 real" in m for m in stats.messages)
    every = StudyData.from_frames(study.episodes, pd.DataFrame(rows).assign(synthetic=True))
    assert compute_stats(every).likert.synthetic is True  # type: ignore[union-attr]


def test_a_metric_figure_draws_each_experiments_means_and_band() -> None:
    """Only the PNG header was checked: a curve drawn at 0 passed every report test."""
    from shared_autonomy.analysis.figures import metric_figure

    summary = pd.DataFrame(
        {
            "metric": "satisfaction",
            "experiment": ["E1", "E1", "E2", "E2"],
            "lh_step": [1, 0, 0, 1],
            "mean": [0.6, 0.4, 0.5, 0.7],
            "ci_low": [0.5, 0.3, 0.4, 0.6],
            "ci_high": [0.7, 0.5, 0.6, 0.8],
        }
    )
    axes = metric_figure(summary, "satisfaction", ["E1", "E2"], marked=[1]).axes[0]
    curves = [line for line in axes.lines if line.get_label() in ("E1", "E2")]
    assert [list(line.get_xdata()) for line in curves] == [[0, 1], [0, 1]]  # by LH step
    assert [list(line.get_ydata()) for line in curves] == [[0.4, 0.6], [0.5, 0.7]]
    bands = [c.get_paths()[0].vertices[:, 1] for c in axes.collections]
    assert [(min(b), max(b)) for b in bands] == [(0.3, 0.7), (0.4, 0.8)]
    assert [line.get_xdata()[0] for line in axes.lines if line.get_linestyle() == ":"] == [1]
