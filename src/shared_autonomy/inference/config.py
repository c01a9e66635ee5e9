"""Settings of the short-horizon fine-tuning (paper §3.1) and the warning of a degenerate posterior.

>>> InferenceConfig().beta == PAPER_BETA
True
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from shared_autonomy.errors import ConfigError

#: The paper's Boltzmann noise factor (§7.1): with it the worked example comes out.
PAPER_BETA = -2.0


class DegeneratePosteriorWarning(UserWarning):
    """The posterior had no mass on any permissible action; the likelihood (renormalised) was
    returned instead."""


@dataclass(frozen=True)
class InferenceConfig:
    """Settings of the short-horizon fine-tuning; the defaults are the paper's rule (§3.1)."""

    beta: float = PAPER_BETA
    """Boltzmann noise factor β ≤ 0 of Eqs. 2–3 (paper §7.1: −2); β = 0 ignores the human."""
    mode: Literal["argmax", "marginal"] = "argmax"
    """``argmax``: the evidence ``g*`` (paper); ``marginal``: ``Σ_g p(g | history) p(g | a, s)``."""
    accumulate: bool = False
    """Carry the goal belief over successive direct actions by recursive Bayes (ours, not paper)."""
    hazard: float = 0.1
    """With ``accumulate``: chance the human switched goal between two direct actions (ours)."""

    def __post_init__(self) -> None:
        if not (isinstance(self.beta, int | float) and math.isfinite(self.beta)):
            raise ConfigError(f"beta = {self.beta!r} must be a finite number <= 0 (paper: -2)")
        if self.beta > 0:
            raise ConfigError(
                f"beta = {self.beta} must be <= 0: a positive β would make the human prefer "
                "far goals (paper §3.1 takes β in R^-, default -2)"
            )
        if self.mode not in ("argmax", "marginal"):
            raise ConfigError(f"mode = {self.mode!r} must be 'argmax' (the paper) or 'marginal'")
        if not (isinstance(self.hazard, int | float) and 0.0 <= self.hazard <= 1.0):
            raise ConfigError(f"hazard = {self.hazard!r} must be a probability in [0, 1]")


DEFAULT_CONFIG = InferenceConfig()
"""The paper's rule, used when no config is given."""
