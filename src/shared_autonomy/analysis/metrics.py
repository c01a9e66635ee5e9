"""The objective metrics of paper §6.3: their names, table labels and better direction.

The names are the episode table's columns (``override_rate`` is a rate; its count is the
episode's ``n_overrides``).

>>> METRICS
('satisfaction', 'override_rate', 'task_return', 'episode_length')
>>> METRIC_LABELS["override_rate"], HIGHER_IS_BETTER["override_rate"]
('User overrides', False)
"""

from __future__ import annotations

METRICS: tuple[str, ...] = ("satisfaction", "override_rate", "task_return", "episode_length")
"""The four objective metrics of paper §6.3, in the order of Tables 4 and 5."""

PER_LENGTH_METRICS: tuple[str, ...] = ("satisfaction_per_length", "override_rate_per_length")
"""Optional columns: the paper's literal satisfaction and override rate, per episode length
(its §6.3 wording), beside ``satisfaction`` and ``override_rate``, which are per autonomous
action shown to the person. Analysed like the others when present; Tables 4/5 and the
hypotheses use :data:`METRICS`."""

HIGHER_IS_BETTER: dict[str, bool] = {
    "satisfaction": True,
    "override_rate": False,
    "task_return": True,
    "episode_length": False,
    "satisfaction_per_length": True,
    "override_rate_per_length": False,
}
"""Direction in which each §6.3 metric improves."""

METRIC_LABELS: dict[str, str] = {
    "satisfaction": "User satisfaction",
    "override_rate": "User overrides",
    "task_return": "Task return",
    "episode_length": "Episode length",
    "satisfaction_per_length": "User satisfaction per episode length",
    "override_rate_per_length": "User overrides per episode length",
}
"""Row names of Tables 4 and 5 (and of the paper's literal per-length rates)."""
