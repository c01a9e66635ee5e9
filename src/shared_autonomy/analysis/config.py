"""What the analysis tests and at which thresholds (:class:`AnalysisConfig`), and its pairs.

>>> AnalysisConfig().lh_steps, AnalysisConfig().pairs
((1, 9), 'paper')
>>> AnalysisConfig(lh_steps=(9, 1)).lh_steps   # the first is the earliest, whatever the order
(1, 9)
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

from shared_autonomy.errors import ConfigError


@dataclass(frozen=True)
class AnalysisConfig:
    """What to test and at which thresholds; defaults are the paper's (§6.3, §7.2–7.3)."""

    lh_steps: tuple[int, ...] = (1, 9)
    """LH steps to compare the experiments at: step 1 and the last step, 9 (Tables 4, 5).
    Kept in ascending order, whatever order they are given in: H1a is judged at the first,
    H1b and H2 at the last."""
    pairs: Literal["paper", "all"] = "paper"
    """Post-hoc pairs: ``paper`` = every experiment vs the reference; ``all`` = every pair."""
    alpha: float = 0.05
    """Significance threshold of the ANOVAs and the Holm-corrected post-hoc tests (§7.2)."""
    reliability_threshold: float = 0.7
    """Cronbach's alpha at or above which a composite Likert score is justified (§6.3)."""
    anova_gate: Literal["p", "p_gg"] = "p"
    """Which ANOVA p-value decides whether post-hoc tests run: the uncorrected one the paper
    reports, or the Greenhouse–Geisser corrected one."""

    def __post_init__(self) -> None:
        if self.pairs not in ("paper", "all"):
            raise ConfigError(f"pairs={self.pairs!r} must be 'paper' or 'all'")
        if self.anova_gate not in ("p", "p_gg"):
            raise ConfigError(f"anova_gate={self.anova_gate!r} must be 'p' or 'p_gg'")
        if not 0.0 < self.alpha < 1.0:
            raise ConfigError(f"alpha={self.alpha} must lie in (0, 1), e.g. 0.05")
        if not self.lh_steps or any(int(s) != s or s < 0 for s in self.lh_steps):
            raise ConfigError(
                f"lh_steps={self.lh_steps} must be one or more non-negative integers, e.g. (1, 9)"
            )
        if len(set(self.lh_steps)) < len(self.lh_steps):
            raise ConfigError(
                f"lh_steps={self.lh_steps} names an LH step twice: give each once, e.g. (1, 9)"
            )
        object.__setattr__(self, "lh_steps", tuple(sorted(self.lh_steps)))


def pair_key(a: str, b: str) -> str:
    """The key of a pair in stats.json.

    >>> pair_key("EXP-1", "EXP-5")
    'EXP-1 vs EXP-5'
    """
    return f"{a} vs {b}"


def pairs_for(experiments: Sequence[str], reference: str, mode: str) -> list[tuple[str, str]]:
    """The post-hoc pairs ``(a, b)``: each experiment vs the reference, or all pairs in order.

    >>> pairs_for(["E1", "E2", "E3"], "E3", "paper")
    [('E1', 'E3'), ('E2', 'E3')]
    >>> pairs_for(["E1", "E2", "E3"], "E3", "all")
    [('E1', 'E2'), ('E1', 'E3'), ('E2', 'E3')]
    """
    if mode == "paper":
        return [(e, reference) for e in experiments if e != reference]
    return list(itertools.combinations(experiments, 2))
