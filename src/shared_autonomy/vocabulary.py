"""Names data written by earlier versions carries, and today's (issue 16's one vocabulary).

A count is ``n_<things>``, a rate ``<thing>_rate``, the per-step rating ``rating`` (README,
"Glossary"). The study database upgrades its columns with these maps
(:mod:`shared_autonomy.store.upgrade`) and the analysis reads old export headers with them
(:mod:`shared_autonomy.analysis.data`): old name → today's.
"""

from __future__ import annotations

EPISODE_RENAMES: dict[str, str] = {
    "executed": "n_executed",
    "positives": "n_positive",
    "negatives": "n_negative",
    "overrides_count": "n_overrides",
    "direct_actions": "n_direct",
    "shown": "n_shown",
    "overrides": "override_rate",
    "overrides_per_length": "override_rate_per_length",
}
"""Episode metrics (the ``episode`` table, ``episodes.csv``)."""

STEP_RENAMES: dict[str, str] = {"satisfaction": "rating"}
"""Step records (the ``step`` table, ``steps.csv``)."""

PRACTICE = "practice"
"""The run name of a participant's practice block (``[procedure] practice``): recorded and
exported, left out of the analysis."""
