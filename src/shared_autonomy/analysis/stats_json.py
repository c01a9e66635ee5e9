"""``stats.json``: the one place where the typed statistics become JSON.

:func:`stats_json` turns an :class:`~.pipeline.Analysis` into the JSON-ready dict whose
shape the package docstring documents (null wherever a value is undefined; LH steps as
string keys); :func:`write_stats_json` writes it. The records' field names are the keys.

>>> json_ready({"a": float("nan"), "b": [1.5, float("inf")]})
{'a': None, 'b': [1.5, None]}
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING, Any

from shared_autonomy.analysis.reproduction import as_json
from shared_autonomy.analysis.results import StudyStats

if TYPE_CHECKING:
    from shared_autonomy.analysis.pipeline import Analysis

SCHEMA = 1
"""Version of the ``stats.json`` layout."""


def json_ready(value: Any) -> Any:
    """``value`` with NaN/inf turned into None and numpy scalars into Python ones."""
    if isinstance(value, dict):
        return {str(k): json_ready(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_ready(v) for v in value]
    if hasattr(value, "item") and not isinstance(value, str):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def settings_entry(stats: StudyStats) -> dict[str, Any]:
    """The ``settings`` entry: the analysis settings with the LH steps analysed and the
    reference experiment."""
    return {
        **asdict(stats.settings),
        "lh_steps": list(stats.lh_steps),
        "reference": stats.reference,
    }


def stats_entries(stats: StudyStats) -> dict[str, Any]:
    """The entries of ``stats.json`` that come from :func:`~.stats.compute_stats`."""
    return {
        "schema": SCHEMA,
        "source": stats.source,
        "settings": settings_entry(stats),
        "experiments": list(stats.experiments),
        "participants": list(stats.participants),
        "results": {
            str(step): {metric: asdict(entry) for metric, entry in metrics.items()}
            for step, metrics in stats.results.items()
        },
        "interaction": {metric: asdict(entry) for metric, entry in stats.interaction.items()},
        "likert": None if stats.likert is None else asdict(stats.likert),
        "decision_times": [asdict(t) for t in stats.decision_times],
        "workload": [asdict(w) for w in stats.workload],
        "order_effects": {
            str(step): {metric: asdict(test) for metric, test in tests.items()}
            for step, tests in stats.order_effects.items()
        },
        "messages": list(stats.messages),
    }


def stats_json(analysis: Analysis) -> dict[str, Any]:
    """The whole content of ``stats.json``, JSON-ready."""
    entries = {
        **stats_entries(analysis.stats),
        "hypotheses": {name: asdict(v) for name, v in analysis.hypotheses.items()},
        "files": list(analysis.files),
        "reproduction": as_json(analysis.reproduction),
    }
    ready: dict[str, Any] = json_ready(entries)
    return ready


def write_stats_json(analysis: Analysis, path: Path) -> Path:
    """Write :func:`stats_json` of ``analysis`` to ``path`` (no NaN: undefined is null)."""
    text = json.dumps(stats_json(analysis), indent=2, allow_nan=False)
    path.write_text(text + "\n", encoding="utf-8")
    return path
