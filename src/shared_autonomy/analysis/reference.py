"""The paper's reported figures (real participants on a Kinova Jaco-2), for comparison only.

Yousefi, Chen, Sharf (IJRR 2025): Table 4 (LH step 1) and Table 5 (the last LH step) give
the post-hoc means ``(EXP-k, EXP-5)`` of the cells that were significant; §7.2 gives the
ANOVA p-values; §7.3 the Cronbach's alphas and the Cohen's d values of Figure 10. A
simulated study is not expected to reproduce them; the report shows them beside ours.

>>> PAPER_MEANS[("first", "satisfaction")]["EXP-1"]
(0.423, 0.778)
"""

from __future__ import annotations

from typing import Final

PAPER_EXPERIMENTS: Final = ("EXP-1", "EXP-2", "EXP-3", "EXP-4", "EXP-5")
"""The experiment names the reference figures refer to (Table 2)."""

PAPER_LH_STEPS: Final = {"first": 1, "last": 9}
"""The paper's LH steps: 1 (Table 4) and the last one, 9 (Table 5; its caption says 10)."""

PAPER_MEANS: Final[dict[tuple[str, str], dict[str, tuple[float, float]]]] = {
    ("first", "satisfaction"): {
        "EXP-1": (0.423, 0.778),
        "EXP-2": (0.530, 0.778),
        "EXP-3": (0.492, 0.778),
        "EXP-4": (0.538, 0.778),
    },
    ("first", "override_rate"): {
        "EXP-1": (0.073, 0.007),
        "EXP-2": (0.104, 0.007),
        "EXP-3": (0.133, 0.007),
        "EXP-4": (0.120, 0.007),
    },
    ("first", "task_return"): {
        "EXP-1": (0.047, 0.091),
        "EXP-2": (0.068, 0.091),
        "EXP-3": (0.067, 0.091),
        "EXP-4": (0.067, 0.091),
    },
    ("first", "episode_length"): {"EXP-3": (16.9, 12.4), "EXP-4": (17.4, 12.4)},
    ("last", "satisfaction"): {"EXP-2": (0.547, 0.736), "EXP-3": (0.538, 0.736)},
    ("last", "task_return"): {"EXP-1": (0.053, 0.078)},
}
"""Means ``(EXP-k, EXP-5)`` of Tables 4 (``first``) and 5 (``last``), significant cells only."""

PAPER_ANOVA_P: Final[dict[tuple[str, str], float]] = {
    ("first", "satisfaction"): 1.55e-6,
    ("first", "override_rate"): 0.0005,
    ("first", "task_return"): 1.48e-6,
    ("first", "episode_length"): 0.007,
    ("last", "satisfaction"): 0.009,
    ("last", "override_rate"): 0.2299,
    ("last", "task_return"): 0.0034,
    ("last", "episode_length"): 0.0464,
}
"""Repeated-measures ANOVA p-values of §7.2.1 and §7.2.2."""

PAPER_CRONBACH_ALPHA: Final[dict[str, float]] = {
    "EXP-1": 0.912,
    "EXP-2": 0.898,
    "EXP-3": 0.864,
    "EXP-4": 0.9,
    "EXP-5": 0.801,
}
"""Cronbach's alpha per experiment (§7.3)."""

PAPER_COHEN_D: Final[dict[tuple[str, str], float]] = {
    ("EXP-5", "EXP-1"): 1.5,
    ("EXP-5", "EXP-2"): 1.0,
    ("EXP-5", "EXP-3"): 0.66,
    ("EXP-5", "EXP-4"): 1.2,
    ("EXP-2", "EXP-1"): 0.5,
    ("EXP-3", "EXP-2"): 0.38,
    ("EXP-4", "EXP-3"): -0.61,
}
"""Cohen's d ``(row, column)`` on the Likert composite quoted in §7.3 (Figure 10)."""

LIKERT_SCALE: Final[tuple[int, int]] = (1, 7)
"""Table 3's 7-point scale (what ``study.questionnaire.SCALE`` draws the synthetic answers on)."""

LIKERT_ITEMS: Final[dict[str, str]] = {
    "1": "I had a sense of control",
    "2": "The system assisted me in achieving my tasks",
    "3": "The communication between me and the system was effective",
    "4": "The system respected my preferences and decision-making choices",
    "5": "I was satisfied with the user interface and interaction design of the system",
}
"""The five 7-point Likert items of Table 3, by item number."""

PAPER_VERDICTS: Final[dict[tuple[str, str], dict[str, str]]] = {
    ("first", "satisfaction"): {"EXP-1": "S", "EXP-2": "S", "EXP-3": "S", "EXP-4": "S"},
    ("first", "override_rate"): {"EXP-1": "S", "EXP-2": "S", "EXP-3": "S", "EXP-4": "S"},
    ("first", "task_return"): {"EXP-1": "S", "EXP-2": "S", "EXP-3": "S", "EXP-4": "S"},
    ("first", "episode_length"): {"EXP-1": "NS", "EXP-2": "NS", "EXP-3": "S", "EXP-4": "S"},
    ("last", "satisfaction"): {"EXP-1": "NS", "EXP-2": "S", "EXP-3": "S", "EXP-4": "NS"},
    ("last", "override_rate"): {"EXP-1": "–", "EXP-2": "–", "EXP-3": "–", "EXP-4": "–"},
    ("last", "task_return"): {"EXP-1": "S", "EXP-2": "NS", "EXP-3": "NS", "EXP-4": "NS"},
    ("last", "episode_length"): {"EXP-1": "NS", "EXP-2": "NS", "EXP-3": "NS", "EXP-4": "NS"},
}
"""The paper's verdict on each pair ``(EXP-k, EXP-5)`` of Tables 4 (``first``) and 5
(``last``): ``S`` = Holm-corrected p < 0.05 with EXP-5 better, ``NS`` = not significant,
``–`` = no post-hoc test (ANOVA not significant). The ``S`` cells are exactly those of
:data:`PAPER_MEANS` (the paper prints means for significant cells only)."""

PAPER_CONCLUSIONS: Final[dict[str, str]] = {
    "H1a": "supported",
    "H1b": "partially supported",
    "H2": "supported",
}
"""The paper's own verdicts (§7.2): "full support for H1a", "partial support for Hypothesis
1b, and it depends on the interaction channels", "we have found support for H2"."""
