"""``analyze``: statistics, tables, figures and the report of one study, written to a directory."""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Literal

import pandas as pd

from shared_autonomy.analysis.config import AnalysisConfig
from shared_autonomy.analysis.data import StudyData
from shared_autonomy.analysis.figures import write_figures
from shared_autonomy.analysis.hypotheses import HypothesisVerdict, assess
from shared_autonomy.analysis.report import write_report
from shared_autonomy.analysis.reproduction import (
    Reproduction,
    ReproductionUnavailable,
    reproduce,
    reproduction_markdown,
    write_reproduction_csv,
)
from shared_autonomy.analysis.results import StudyStats
from shared_autonomy.analysis.stats import compute_stats
from shared_autonomy.analysis.stats_json import json_ready, write_stats_json
from shared_autonomy.analysis.tables import write_tables
from shared_autonomy.errors import ConfigError
from shared_autonomy.files import publish, staging_folder

__all__ = ["Analysis", "analyze", "json_ready"]


@dataclass(frozen=True)
class Analysis:
    """What :func:`analyze` found and wrote: the content of ``stats.json``, as records."""

    stats: StudyStats
    """Every statistic; its ``messages`` include the figures' skip notes."""
    hypotheses: Mapping[str, HypothesisVerdict]
    """H1a, H1b and H2 from the tests (:mod:`~.hypotheses`)."""
    reproduction: Reproduction | ReproductionUnavailable
    """The study beside the paper's Tables 4 and 5 (:mod:`~.reproduction`)."""
    files: tuple[str, ...]
    """Names of the files written into the output directory, sorted."""


def analyze(
    data: StudyData,
    out_dir: str | Path,
    lh_steps: Sequence[int] = (1, 9),
    pairs: Literal["paper", "all"] = "paper",
    settings: AnalysisConfig | None = None,
) -> Analysis:
    """Analyse ``data`` and write stats.json, tables.md, CSVs, PNGs and report.html.

    Besides the statistics, the study is set beside the paper's Tables 4 and 5
    (:mod:`~shared_autonomy.analysis.reproduction`): ``Analysis.reproduction``.

    ``settings``, when given, overrides ``lh_steps`` and ``pairs``. Returns the records that
    ``stats.json`` holds (:func:`~.stats_json.stats_json` gives its dict).
    """
    settings = settings or AnalysisConfig(lh_steps=tuple(int(s) for s in lh_steps), pairs=pairs)
    out = Path(out_dir)
    with staging_folder(out, ".analysis-partial-") as staging:
        analysis = _write_analysis(data, settings, staging)
        _publish(staging, out, analysis.files)
    return analysis


def _write_analysis(data: StudyData, settings: AnalysisConfig, out: Path) -> Analysis:
    """Every output file of the analysis, into the folder ``out``."""
    stats = compute_stats(data, settings)
    ended = ended_note(data.episodes)
    if ended:
        stats = replace(stats, messages=(*stats.messages, ended))
    hypotheses = assess(stats)
    reproduction = reproduce(stats)
    written = write_tables(data, stats, out, [reproduction_markdown(reproduction)])
    written += write_reproduction_csv(reproduction, out)
    figures, notes = write_figures(data, stats, out)
    stats = replace(stats, messages=(*stats.messages, *notes))
    report = write_report(data, stats, hypotheses, figures, out, reproduction)
    files = [p.name for p in [*written, *figures, report]]
    analysis = Analysis(stats, hypotheses, reproduction, tuple(sorted([*files, "stats.json"])))
    write_stats_json(analysis, out / "stats.json")
    return analysis


def _publish(staging: Path, out: Path, names: Sequence[str]) -> None:
    """Move the files ``names`` from ``staging`` into ``out``, ``stats.json`` (the index) last,
    and remove the files an earlier analysis into ``out`` listed that this one did not write
    (a rerun left, say, the Likert tables of a questionnaire it no longer had beside its own
    ``stats.json``). A file of ``out`` no ``stats.json`` lists is never touched."""
    earlier = _listed_files(out / "stats.json")
    blocked = [name for name in names if (out / name).is_dir()]
    if blocked:
        raise ConfigError(
            f"--out {str(out)!r} holds a folder named {blocked[0]!r}, where the analysis writes "
            "a file: move it away, or give another --out"
        )
    try:
        publish(staging, out, sorted(names, key=lambda n: n == "stats.json"), earlier)
    except OSError as error:
        raise ConfigError(f"--out {str(out)!r}: cannot write the analysis ({error})") from None


def _listed_files(index: Path) -> set[str]:
    """The plain file names an earlier ``stats.json`` lists (none if it is not one)."""
    try:
        listed = json.loads(index.read_text(encoding="utf-8")).get("files", [])
    except (OSError, ValueError, AttributeError):
        return set()
    if not isinstance(listed, list):
        return set()
    return {
        name
        for name in listed
        if isinstance(name, str) and name and Path(name).name == name and name not in (".", "..")
    }


def ended_note(episodes: pd.DataFrame) -> str:
    """The note that some episodes were ended early by the experimenter (``ended_by``), or "".

    They are analysed as the truncated episodes they are stored as; a study that should leave
    them out filters the exported ``episodes.csv`` and analyses that.

    >>> ended_note(pd.DataFrame({"ended_by": [None, "experimenter"], "participant": ["H1"] * 2,
    ...                          "experiment": ["EXP-1", "EXP-2"], "lh_step": [0, 3]}))
    '1 episode was ended early by the experimenter (H1 EXP-2 LH 3): analysed as truncated.'
    """
    if "ended_by" not in episodes.columns:
        return ""
    ended = episodes[episodes["ended_by"].notna()]
    if not len(ended):
        return ""
    rows = zip(ended["participant"], ended["experiment"], ended["lh_step"], strict=True)
    which = ", ".join(f"{who} {experiment} LH {step}" for who, experiment, step in rows)
    count = f"{len(ended)} episode{'s were' if len(ended) > 1 else ' was'}"
    return f"{count} ended early by the experimenter ({which}): analysed as truncated."
