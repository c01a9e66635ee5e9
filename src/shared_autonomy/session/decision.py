"""What the autonomy decides at a state: the policy it asks, and the decision it shows.

>>> import numpy as np
>>> UniformPolicy().probabilities(np.zeros(3, np.float32), np.array([True, True, False, True]))
array([0.33333333, 0.33333333, 0.        , 0.33333333])
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from shared_autonomy.env.layout import Cell
from shared_autonomy.transitions import Source

FloatArray = NDArray[np.float64]


class PolicyLike(Protocol):
    """Anything that gives action probabilities for one encoded state and its mask."""

    def probabilities(
        self, obs: NDArray[np.float32], mask: NDArray[np.bool_]
    ) -> NDArray[np.float64]: ...


class UniformPolicy:
    """Equal probability on every permissible action (a baseline and a test double)."""

    def probabilities(self, obs: NDArray[np.float32], mask: NDArray[np.bool_]) -> FloatArray:
        weights = np.asarray(mask, dtype=np.float64)
        probs: FloatArray = weights / weights.sum(axis=-1, keepdims=True)
        return probs


@dataclass(frozen=True, eq=False)
class Decision:
    """The autonomy's decision at ``s``: what it shows, and what every record of the step shares."""

    obs: NDArray[np.float32]
    mask: NDArray[np.bool_]
    probs: FloatArray
    """The probabilities the proposal is the ``argmax`` of (π_sh when SHFT aligned it)."""
    prior: FloatArray
    """π0 at ``s``."""
    likelihood: FloatArray | None
    """``p(g* | a, s)`` when SHFT aligned the decision, else ``None``."""
    goal: Cell | None
    """g* of the open short-horizon step, if any (recorded in EXP-4 too)."""
    assisted: bool = False
    """The arbitration changed π0's distribution (``probs`` is not ``prior``)."""

    @property
    def proposal(self) -> int:
        """``argmax`` of :attr:`probs` (the first maximum, as ``np.argmax``)."""
        probs = self.probs.tolist()
        return probs.index(max(probs))  # type: ignore[no-any-return]

    @property
    def source(self) -> Source:
        if self.likelihood is not None:
            return Source.SHFT
        return Source.ASSISTED if self.assisted else Source.AUTONOMY


def behaviour_prob(probs: FloatArray, action: int, remaining: list[int], source: Source) -> float:
    """Probability of ``action`` under the behaviour that chose it (see Transition)."""
    if source is Source.NEXT_BEST:
        mass = float(sum(probs[a] for a in remaining))
        return float(probs[action]) / mass if mass > 0 else 1.0 / len(remaining)
    return float(probs[action])
