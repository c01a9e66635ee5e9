"""The paper's arbitration: policy *adapting* by short-horizon fine-tuning (SHFT, §3.1, Eqs. 1–3).

The human's direct action enters π0's observation (the autonomy acts after the human, §5.2.1) and
opens a short-horizon step whose evidence ``g*`` is inferred by Bayesian goal inference (Eq. 2);
while the step is open the proposal is the ``argmax`` of the aligned posterior
``π_sh(a | g*, s) ∝ p(g* | a, s) π0(a | s)`` (Eqs. 1 and 3). This is what
:class:`~shared_autonomy.session.Session` did before arbitration was an interface, number for
number (the tests run Table 2's experiments through it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shared_autonomy.arbitration.base import Arbitrated, Situation
from shared_autonomy.errors import ConfigError
from shared_autonomy.inference import InferenceConfig


class Adapting:
    """SHFT: the aligned posterior while a short-horizon step is open, π0 otherwise."""

    name = "adapting"
    inference: InferenceConfig | None = None
    """The SH step's settings when they are the arbitration's own (``None``: the study's
    ``[inference]``, the paper's rule by default)."""

    def arbitrate(self, situation: Situation) -> Arbitrated:
        s = situation
        aligned = s.shft.aligned(s.cell, s.goal_space, s.prior, s.mask)
        if aligned is None:
            return Arbitrated(s.prior)
        return Arbitrated(
            np.array(aligned.posterior),
            goal=aligned.goal,
            likelihood=np.array(aligned.likelihoods),
            assisted=True,
        )


@dataclass(frozen=True)
class AdaptingMarginalConfig:
    """Settings of ``adapting-marginal`` (the project's own, not the paper's)."""

    beta: float = -2.0
    """Boltzmann noise factor of Eqs. 2–3 (the paper's)."""
    hazard: float = 0.1
    """Chance the person switched goal between two direct actions."""

    def __post_init__(self) -> None:
        try:
            self.inference()
        except ConfigError as error:
            raise ConfigError(f"arbitration 'adapting-marginal': {error}") from None

    def inference(self) -> InferenceConfig:
        """The SH step's settings these make (checked as the study's ``[inference]`` is)."""
        return InferenceConfig(beta=self.beta, mode="marginal", accumulate=True, hazard=self.hazard)


class AdaptingMarginal(Adapting):
    """Policy adapting with the goal belief of *every* direct action so far: the SH step keeps
    ``p(g | history)`` by recursive Bayes with a goal-switch ``hazard`` (``accumulate``) and
    aligns with the goal-marginal likelihood ``Σ_g p(g | history) p(g | a, s)`` instead of the
    single evidence ``g*`` (``mode = "marginal"``, see
    :class:`~shared_autonomy.inference.InferenceConfig`).
    """

    name = "adapting-marginal"

    def __init__(self, config: AdaptingMarginalConfig | None = None) -> None:
        self.inference = (config or AdaptingMarginalConfig()).inference()
