"""One replicate of a power analysis: a whole simulated study, then the tests at every count.

A replicate runs the protocol with the largest participant count into its own database
(``replicates/r007.sqlite``; an interrupted replicate resumes there like any study), then
analyses its first ``n`` participants for every count ``n`` with the same pipeline as
``shared-autonomy analyze`` (RM-ANOVA, Holm-corrected post-hoc tests, the hypotheses'
verdicts) and stores which tests came out significant in ``replicates/r007.json``. That file
is written last, atomically: a replicate either has it, and is finished, or is rerun. Then the
database is removed (unless ``keep_databases``): the record is the replicate's result, and its
``seed`` remakes the study (``shared-autonomy study --seed SEED --participants N ...``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from shared_autonomy import json_values
from shared_autonomy.analysis.config import pairs_for
from shared_autonomy.analysis.data import StudyData, natural_key
from shared_autonomy.analysis.hypotheses import assess
from shared_autonomy.analysis.load import study_from_frames
from shared_autonomy.analysis.numeric import complete_cases
from shared_autonomy.analysis.results import StudyStats
from shared_autonomy.analysis.stats import cell_table, compute_stats
from shared_autonomy.errors import ConfigError
from shared_autonomy.files import replacing
from shared_autonomy.power.config import PowerConfig
from shared_autonomy.study.config import StudyConfig

REPLICATE_SCHEMA = 1
"""Version of a replicate's JSON record; records of another version are rerun."""


def replicate_seed(seed: int, replicate: int) -> int:
    """The study seed of one replicate: independent streams from one power-analysis seed.

    >>> replicate_seed(0, 0) == replicate_seed(0, 0) != replicate_seed(0, 1)
    True
    """
    state = np.random.SeedSequence([seed, replicate, 0x90E5]).generate_state(1, np.uint32)
    return int(state[0] >> 1)


@dataclass(frozen=True)
class ReplicateSpec:
    """Everything a worker needs to run one replicate (picklable)."""

    config: PowerConfig
    index: int
    folder: str
    """The ``replicates`` folder of the power analysis."""

    @property
    def name(self) -> str:
        return f"r{self.index + 1:03d}"

    @property
    def db(self) -> str:
        return str(Path(self.folder) / f"{self.name}.sqlite")

    @property
    def record(self) -> Path:
        return Path(self.folder) / f"{self.name}.json"

    def study(self) -> StudyConfig:
        """The replicate's study: the protocol, the largest count, the replicate's seed."""
        base = self.config.study
        return replace(
            base,
            name=f"{base.name}-power-{self.name}",
            seed=replicate_seed(base.seed, self.index),
            participants=self.config.largest,
        )


def run_replicate(spec: ReplicateSpec) -> dict[str, Any]:
    """Run (or resume) one replicate, test it at every count, store and return its record."""
    from shared_autonomy.store import read_study_frames
    from shared_autonomy.study.runner import run_study

    study = spec.study()
    run_study(study, spec.db, steps=spec.config.steps)
    data = study_from_frames(read_study_frames(spec.db, steps=False), spec.db)
    record = replicate_record(spec.config, data, spec.index, study.seed)
    write_atomically(spec.record, record)
    if not spec.config.keep_databases:
        remove_database(spec)
    return record


def remove_database(spec: ReplicateSpec) -> None:
    """Delete the replicate's study database (and SQLite's side files), if there."""
    for suffix in ("", "-wal", "-shm", "-journal"):
        Path(spec.db + suffix).unlink(missing_ok=True)


def replicate_record(config: PowerConfig, data: StudyData, index: int, seed: int) -> dict[str, Any]:
    """Which tests are significant with the first ``n`` participants, for every count ``n``,
    and the participants × experiments values the analytic power is estimated from."""
    people = sorted(data.participants, key=natural_key)
    if len(people) < config.largest:
        raise ConfigError(
            f"replicate {index + 1} holds {len(people)} participants, fewer than "
            f"{config.largest}: its database is not this power analysis's; give another --out"
        )
    settings = config.analysis
    significant = {}
    for n in config.participants:
        stats = compute_stats(_first(data, set(people[:n])), settings)
        significant[str(n)] = outcomes(stats, config)
    return {
        "schema": REPLICATE_SCHEMA,
        "replicate": index + 1,
        "seed": seed,
        "significant": significant,
        "cells": cells(data, config),
        "database_kept": config.keep_databases,
    }


def outcomes(stats: StudyStats, config: PowerConfig) -> dict[str, bool]:
    """Every test of one analysis, significant or not, by its power-analysis name.

    Power is the chance that *this analysis* reports a test significant, so a test it cannot
    run counts as not significant, as its report would show it: e.g. an RM-ANOVA without
    within-subject error variance, which an integer metric (episode length) can give with 2
    or 3 participants although the experiments' means differ (F is undefined there, where
    pingouin reports F = inf). With the default protocol's 6 or more participants it did not
    occur in 36 ANOVAs the power review counted."""
    verdicts = assess(stats)
    out = {h: verdicts[h].verdict == "supported" for h in config.judged}
    alpha = stats.settings.alpha
    pairs = pairs_for(stats.experiments, stats.reference, config.pairs)
    for step, by_metric in stats.results.items():
        for metric, result in by_metric.items():
            out[f"anova/{metric}/lh{step}"] = result.significant
            for a, b in pairs:
                test = result.posthoc.get(f"{a} vs {b}")
                out[f"posthoc/{metric}/lh{step}/{a} vs {b}"] = bool(test and test.significant)
    gate = stats.settings.anova_gate
    for metric, interaction in stats.interaction.items():
        p = interaction.p_gg if gate == "p_gg" else interaction.p
        out[f"interaction/{metric}"] = bool(interaction.testable and p is not None and p < alpha)
    return out


def cells(data: StudyData, config: PowerConfig) -> dict[str, list[list[float]]]:
    """Per ANOVA: the complete participants × experiments values of the whole replicate."""
    out = {}
    for step in config.lh_steps:
        for metric in data.metrics:
            wide = cell_table(data.episodes, step, metric, data.experiments)
            complete, _ = complete_cases(wide, list(wide.index))
            out[f"anova/{metric}/lh{step}"] = complete.to_numpy(dtype=float).tolist()
    return out


def _first(data: StudyData, kept: set[str]) -> StudyData:
    episodes = data.episodes[data.episodes["participant"].isin(kept)]
    answers = data.questionnaire[data.questionnaire["participant"].isin(kept)]
    return replace(data, episodes=episodes, questionnaire=answers, steps=None)


def read_record(path: Path) -> dict[str, Any] | None:
    """A finished replicate's record, or ``None`` when absent, unreadable or outdated."""
    try:
        record = json_values.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(record, Mapping) or record.get("schema") != REPLICATE_SCHEMA:
        return None
    return dict(record)


def write_atomically(path: Path, value: Any) -> None:
    """``value`` as JSON at ``path`` (:mod:`~shared_autonomy.json_values`), complete or not at
    all (written beside, then renamed)."""
    text = json_values.dumps(value, indent=1, sort_keys=True)  # standard JSON: no bare NaN
    with replacing(path) as partial:
        partial.write_text(text, encoding="utf-8")
