"""The objective metrics of paper §6.3: their names, table labels and better direction.

>>> METRICS
('satisfaction', 'overrides', 'task_return', 'episode_length')
>>> METRIC_LABELS["overrides"], HIGHER_IS_BETTER["overrides"]
('User overrides', False)
"""

from __future__ import annotations

METRICS: tuple[str, ...] = ("satisfaction", "overrides", "task_return", "episode_length")
"""The four objective metrics of paper §6.3, in the order of Tables 4 and 5."""

PER_LENGTH_METRICS: tuple[str, ...] = ("satisfaction_per_length", "overrides_per_length")
"""Optional columns: the paper's literal satisfaction and overrides, per episode length (its
§6.3 wording), beside ``satisfaction`` and ``overrides``, which are per autonomous action shown
to the person. Analysed like the others when present; Tables 4/5 and the hypotheses use
:data:`METRICS`."""

HIGHER_IS_BETTER: dict[str, bool] = {
    "satisfaction": True,
    "overrides": False,
    "task_return": True,
    "episode_length": False,
    "satisfaction_per_length": True,
    "overrides_per_length": False,
}
"""Direction in which each §6.3 metric improves."""

METRIC_LABELS: dict[str, str] = {
    "satisfaction": "User satisfaction",
    "overrides": "User overrides",
    "task_return": "Task return",
    "episode_length": "Episode length",
    "satisfaction_per_length": "User satisfaction per episode length",
    "overrides_per_length": "User overrides per episode length",
}
"""Row names of Tables 4 and 5 (and of the paper's literal per-length rates)."""
