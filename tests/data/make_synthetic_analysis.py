"""Record what ``analyze`` writes for the synthetic study (tests/data/synthetic_analysis/).

Issue 16 turns the statistics into typed records without changing anything a user sees.
This script ran once on main *before* that change (commit f9aca0e); the test
``tests/analysis/test_analysis_recorded.py`` reruns the same analyses and compares
``stats.json``, ``tables.md`` and every CSV byte for byte with what was recorded here. Rerun
it only when a change is *meant* to move the output, and say so in the CHANGELOG. (It was
rerun four times since: for issue 16's renamed metrics ``override_rate`` and
``override_rate_per_length``, the values did not move; for issue 15's decision times,
workload and order effects, which add the keys ``"decision_times": []``, ``"workload": []``
and ``"order_effects": {}`` to ``stats.json`` (a synthetic study has none of them) and change
nothing else, checked key by key; for issue 17's numpy ANOVAs, every number within 3e-13; and
when the Greenhouse–Geisser ε and Cronbach's alpha stopped summing through BLAS, so that the
files are the same on every CPU: 109 numbers moved by at most 8e-15, relative, every other
character unchanged.)

    python tests/data/make_synthetic_analysis.py [OUT]  # default: tests/data/synthetic_analysis/

Each case is one analysis of (a variant of) tests/data/synthetic_study; between them they
reach the paper's settings, all pairs with the Greenhouse–Geisser gate, left-out
participants, absent and constant cells, the per-length rates, and a study the paper's
tables cannot be set beside. ``source`` is set to a path relative to the repository so
that the files do not depend on where the checkout lives.
"""

from __future__ import annotations

import dataclasses
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

from shared_autonomy.analysis import AnalysisConfig, StudyData, analyze, load_study

HERE = Path(__file__).resolve().parent
STUDY = HERE / "synthetic_study"
OUT = HERE / "synthetic_analysis"
SOURCE = "tests/data/synthetic_study"
RECORDED = ("stats.json", "tables.md", "*.csv")
"""The files compared (the PNGs and report.html hold matplotlib's and the package's version)."""


def _paper() -> tuple[StudyData, AnalysisConfig]:
    return load_study(STUDY), AnalysisConfig()


def _all_pairs() -> tuple[StudyData, AnalysisConfig]:
    settings = AnalysisConfig(lh_steps=(1, 5, 9, 12), pairs="all", alpha=0.01, anova_gate="p_gg")
    return load_study(STUDY), settings


def _gaps() -> tuple[StudyData, AnalysisConfig]:
    data = load_study(STUDY)
    episodes = data.episodes.copy()
    at = episodes["lh_step"]
    drop = (episodes["participant"] == "P03") & (episodes["experiment"] == "EXP-2") & (at == 1)
    drop |= (episodes["experiment"] == "EXP-3") & (at == 9)
    episodes = episodes[~drop].copy()
    episodes.loc[episodes["lh_step"] == 9, "override_rate"] = 0.0
    episodes["satisfaction_per_length"] = episodes["satisfaction"] * 2 / 3
    episodes["override_rate_per_length"] = episodes["override_rate"] * 2 / 3
    answers = data.questionnaire
    gone = (answers["participant"] == "P04") & (answers["experiment"] == "EXP-1")
    gone &= answers["item"] == "2"
    data = StudyData.from_frames(
        episodes,
        answers[~gone],
        data.steps,
        data.settings,
        data.experiments,
        data.reference,
        data.descriptions,
        data.source,
    )
    return data, AnalysisConfig()


def _two_experiments() -> tuple[StudyData, AnalysisConfig]:
    episodes = load_study(STUDY / "episodes.csv").episodes
    two = episodes[episodes["experiment"].isin(["EXP-1", "EXP-5"])]
    return StudyData.from_frames(two), AnalysisConfig(lh_steps=(1,))


CASES: dict[str, Callable[[], tuple[StudyData, AnalysisConfig]]] = {
    "paper": _paper,
    "all_pairs": _all_pairs,
    "gaps": _gaps,
    "two_experiments": _two_experiments,
}
"""Case name → (study data, analysis settings)."""


def run(case: str, out: Path) -> list[Path]:
    """Analyse one case into ``out``; return the recorded files, sorted by name."""
    data, settings = CASES[case]()
    data = dataclasses.replace(data, source=SOURCE)
    analyze(data, out, settings=settings)
    return sorted({p for pattern in RECORDED for p in out.glob(pattern)})


def record(root: Path = OUT) -> None:
    """Write every case's recorded files under ``root/<case>/``."""
    for case in CASES:
        target = root / case
        target.mkdir(parents=True, exist_ok=True)
        for old in target.iterdir():
            old.unlink()
        with tempfile.TemporaryDirectory() as tmp:
            for path in run(case, Path(tmp)):
                (target / path.name).write_bytes(path.read_bytes())
        print(f"{case}: {len(list(target.iterdir()))} files in {target}")


if __name__ == "__main__":
    record(Path(sys.argv[1]) if len(sys.argv) > 1 else OUT)
