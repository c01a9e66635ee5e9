"""What a power analysis runs: the study protocol, the participant counts, the replicates.

>>> config = PowerConfig(participants=(6, 10), replicates=4)
>>> config.largest, config.lh_steps, config.hypotheses
(10, (1, 9), ('H1a', 'H1b', 'H2'))
>>> PowerConfig(participants=(1, 10))  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
shared_autonomy.errors.ConfigError: --participants 1 is below 2: a repeated-measures test ...
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

from shared_autonomy import __version__
from shared_autonomy.analysis.config import AnalysisConfig
from shared_autonomy.analysis.hypotheses import STATEMENTS
from shared_autonomy.errors import ConfigError
from shared_autonomy.policy.shipped import resolve_policy
from shared_autonomy.study.config import StudyConfig
from shared_autonomy.study.runner import STEP_RECORDS

HYPOTHESES = tuple(STATEMENTS)
"""The paper's hypotheses a power analysis can report (§6.5): H1a, H1b, H2."""


@dataclass(frozen=True)
class PowerConfig:
    """A simulation-based power analysis of one study protocol (paper §6).

    Each replicate is the whole protocol (``study``) run with :attr:`largest` simulated
    participants from its own study seed; the test for ``n`` participants analyses that
    replicate's first ``n`` of them, a random sample of ``n`` from the same population. So
    the replicates of one participant count are independent, and the counts share their
    draws (common random numbers: the curve over counts is not blurred by fresh noise at
    every point).
    """

    study: StudyConfig = field(default_factory=StudyConfig)
    """The protocol: layout, base policy, experiments, episodes, population, learning."""
    participants: tuple[int, ...] = (6, 10, 16, 24)
    """The participant counts to compute the power at (each at least 2)."""
    replicates: int = 20
    """Independent simulated studies per participant count."""
    steps: str = "all"
    """Per-step records of each replicate: ``all`` or ``none`` (only what the tests read)."""
    hypotheses: tuple[str, ...] = ()
    """The hypotheses drawn in the figure (every test's power is reported regardless); empty,
    the default: every one the protocol can judge (:attr:`judged`). One named here that it
    cannot judge is refused."""
    pairs: Literal["paper", "all"] = "paper"
    """Post-hoc pairs, as ``analyze --pairs``: each experiment vs the reference, or all."""
    alpha: float = 0.05
    keep_databases: bool = False
    """Keep each replicate's study database once its record is written (for the default
    protocol about 24 MB with ``steps="none"``, 190 MB with every step and checkpoint); by
    default it is removed: the record holds what the power needs and its seed remakes the
    study."""

    def __post_init__(self) -> None:
        counts = self.participants
        if not counts:
            raise ConfigError("--participants is empty: give counts such as 6,10,16,24")
        for n in counts:
            if isinstance(n, bool) or not isinstance(n, int):
                raise ConfigError(f"--participants {n!r} must be a whole number, e.g. 10")
            if n < 2:
                raise ConfigError(
                    f"--participants {n} is below 2: a repeated-measures test needs at least "
                    "2 participants per replicate"
                )
        if len(set(counts)) != len(counts):
            raise ConfigError(f"--participants {list(counts)} lists a count twice")
        object.__setattr__(self, "participants", tuple(sorted(counts)))
        replicates = self.replicates
        if isinstance(replicates, bool) or not isinstance(replicates, int) or replicates < 1:
            raise ConfigError(f"--replicates {replicates!r} must be a whole number >= 1, e.g. 20")
        if self.steps not in STEP_RECORDS:
            raise ConfigError(f"--steps {self.steps!r} must be one of {', '.join(STEP_RECORDS)}")
        unknown = [h for h in self.hypotheses if h not in HYPOTHESES]
        if unknown:
            raise ConfigError(
                f"--hypotheses {','.join(self.hypotheses)!r} names {unknown[0]}: choose from "
                f"{', '.join(HYPOTHESES)}"
            )
        if len(self.study.experiments) < 2:
            raise ConfigError(
                f"--experiments {','.join(self.study.experiments)}: the tests compare "
                "experiments, and one leaves nothing to compare (every power would read 0): "
                "give at least 2, e.g. 1,5"
            )
        if self.study.episodes < 2:
            raise ConfigError(
                f"--episodes {self.study.episodes} leaves no LH step after the warm-up: the "
                "tests compare the experiments at LH step 1 and the last; give at least 2"
            )
        unjudged = [h for h in self.hypotheses if h not in self.judged]
        if unjudged:
            raise ConfigError(
                f"--hypotheses {','.join(self.hypotheses)!r}: {unjudged[0]} compares the last LH "
                f"step with the first, and --episodes {self.study.episodes} has one: give "
                f"--episodes 3 or more, or leave {unjudged[0]} out"
            )
        object.__setattr__(self, "hypotheses", self.hypotheses or self.judged)
        self.analysis  # checks pairs and alpha  # noqa: B018

    @property
    def largest(self) -> int:
        """The participants each replicate runs: the largest count."""
        return max(self.participants)

    @property
    def lh_steps(self) -> tuple[int, ...]:
        """The LH steps tested: 1 (after the warm-up) and the last (the paper's 1 and 9)."""
        last = self.study.episodes - 1
        return (1,) if last == 1 else (1, last)

    @property
    def judged(self) -> tuple[str, ...]:
        """The hypotheses the protocol can judge. H1b compares the last LH step with the first:
        with only one (``--episodes 2``) it is left out of the tests, and of the figure, rather
        than reported at power 0 (every replicate "not testable").

        >>> PowerConfig(StudyConfig(episodes=2)).judged
        ('H1a', 'H2')
        """
        return tuple(h for h in HYPOTHESES if h != "H1b" or len(self.lh_steps) > 1)

    @property
    def analysis(self) -> AnalysisConfig:
        """The tests each replicate runs: the same pipeline as ``shared-autonomy analyze``."""
        pairs = self.pairs
        if pairs not in ("paper", "all"):
            raise ConfigError(f"--pairs {pairs!r} must be 'paper' or 'all'")
        return AnalysisConfig(lh_steps=self.lh_steps, pairs=pairs, alpha=self.alpha)

    def identity(self) -> dict[str, Any]:
        """What must match for a rerun into the same folder to continue it (the replicate
        count may grow, the workers and backend may change)."""
        study = self.study
        return {
            "study": {
                "name": study.name,
                "seed": study.seed,
                "layout": study.layout,
                "policy": study.policy,
                # The weights, not only their file's name: a file replaced between two runs
                # into one folder would otherwise pool two policies' replicates.
                "policy_sha256": resolve_policy(study)[0].weights_sha256(),
                "experiments": list(study.experiments),
                "episodes": study.episodes,
            },
            "settings": self.study.settings(),
            # Another version's replicates may differ in any figure: never pooled.
            "version": __version__,
            "participants": list(self.participants),
            "steps": self.steps,
            "pairs": self.pairs,
            "alpha": self.alpha,
        }
