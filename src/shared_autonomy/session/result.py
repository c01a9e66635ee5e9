"""The record of one episode and its per-episode metrics (paper §6.3).

>>> from shared_autonomy.transitions import Transition
>>> EpisodeResult([], terminated=True, truncated=False, elapsed=0.0).satisfaction
0.0
"""

from __future__ import annotations

from dataclasses import dataclass

from shared_autonomy.transitions import Source, Transition


@dataclass
class EpisodeResult:
    """Every transition of one episode and the per-episode metrics of paper §6.3."""

    transitions: list[Transition]
    terminated: bool
    truncated: bool
    elapsed: float
    """Option time of the episode, s."""
    n_direct: int = 0
    """Direct actions the human gave (at plan starts and after overrides)."""

    @property
    def length(self) -> int:
        """Actions the robot performed, overridden ones included (each was executed, then
        undone): the denominator of the paper's literal per-length metrics."""
        return len(self.transitions)

    @property
    def n_shown(self) -> int:
        """Autonomous actions shown to the person (every record whose source is not
        ``human``: proposals of π0 or SHFT, next-best ones, and the overridden ones): the
        actions the person could rate, the denominator of the §6.3 rates."""
        return sum(t.source is not Source.HUMAN for t in self.transitions)

    @property
    def n_executed(self) -> int:
        """Actions that moved the world (the length without the overridden ones)."""
        return sum(t.source is not Source.OVERRIDDEN for t in self.transitions)

    @property
    def n_positive(self) -> int:
        return sum(t.rating > 0 for t in self.transitions)

    @property
    def n_negative(self) -> int:
        return sum(t.rating < 0 for t in self.transitions)

    @property
    def n_overrides(self) -> int:
        return sum(t.override for t in self.transitions)

    @property
    def satisfaction(self) -> float:
        """User satisfaction (§6.3): positive evaluations per autonomous action shown.

        The person's own direct actions cannot be rated, so they are not in the denominator
        (dividing by them would lower the experiments that allow direct actions by design).
        """
        return self.n_positive / max(self.n_shown, 1)

    @property
    def override_rate(self) -> float:
        """User overrides (§6.3): overrides per autonomous action shown."""
        return self.n_overrides / max(self.n_shown, 1)

    @property
    def satisfaction_per_length(self) -> float:
        """The paper's literal user satisfaction: positive evaluations per episode length."""
        return self.n_positive / max(self.length, 1)

    @property
    def override_rate_per_length(self) -> float:
        """The paper's literal user overrides: overrides per episode length."""
        return self.n_overrides / max(self.length, 1)

    @property
    def task_return(self) -> float:
        """Σ R1 over the episode (the task reward, whatever the experiment's weights)."""
        return float(sum(_task_r1(t) for t in self.transitions))

    @property
    def success(self) -> bool:
        return self.terminated


def _task_r1(transition: Transition) -> float:
    value = transition.info.get("task_r1", transition.r1)
    return float(value) if isinstance(value, int | float) else 0.0
