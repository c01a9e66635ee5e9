"""The paper's arbitration: policy *adapting* by short-horizon fine-tuning (SHFT, §3.1, Eqs. 1–3).

The human's direct action enters π0's observation (the autonomy acts after the human, §5.2.1) and
opens a short-horizon step whose evidence ``g*`` is inferred by Bayesian goal inference (Eq. 2);
while the step is open the proposal is the ``argmax`` of the aligned posterior
``π_sh(a | g*, s) ∝ p(g* | a, s) π0(a | s)`` (Eqs. 1 and 3). This is what
:class:`~shared_autonomy.session.Session` did before arbitration was an interface, number for
number (the tests run Table 2's experiments through it).
"""

from __future__ import annotations

import numpy as np

from shared_autonomy.arbitration.base import Arbitrated, Situation


class Adapting:
    """SHFT: the aligned posterior while a short-horizon step is open, π0 otherwise."""

    name = "adapting"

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
