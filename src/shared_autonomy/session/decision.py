"""What the autonomy decides at a state: the policy it asks, and the decision it shows.

>>> import numpy as np
>>> UniformPolicy().probabilities(np.zeros(3, np.float32), np.array([True, True, False, True]))
array([0.33333333, 0.33333333, 0.        , 0.33333333])
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from shared_autonomy.env.layout import Cell
from shared_autonomy.errors import ConfigError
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


def checked_prior(probs: NDArray[np.float64], mask: NDArray[np.bool_], policy: object) -> None:
    """Refuse a base policy's output that is not a distribution on the permissible actions:
    a NaN became the executed action with a NaN behaviour probability, and mass on a masked
    action an environment error that did not name the policy.

    >>> checked_prior(np.array([0.2, 0.8, 0.0, 0.0]), np.array([1, 1, 1, 0], bool), None)
    >>> checked_prior(np.array([0.1, 0.1, 0.1, 0.7]), np.array([1, 1, 1, 0], bool), None)
    Traceback (most recent call last):
    ...
    shared_autonomy.errors.ConfigError: the base policy (NoneType) gave the probabilities [0.1, ...
    """
    values, allowed = probs.tolist(), mask.tolist()
    total = 0.0
    for p, ok in zip(values, allowed, strict=True):
        if not (p >= 0.0 and math.isfinite(p)) or (p > 0.0 and not ok):
            break
        total += p
    else:
        if total > 0.0:
            return
    raise ConfigError(
        f"the base policy ({type(policy).__name__}) gave the probabilities {values} where the "
        f"permissible actions are {allowed}: a policy must give finite, non-negative "
        "probabilities, 0 on every impermissible action and some mass on a permissible one "
        "(mask its output with the mask it is given)"
    )


def policy_prior(
    policy: PolicyLike, obs: NDArray[np.float32], mask: NDArray[np.bool_]
) -> FloatArray:
    """π0 at an encoded state: ``policy``'s probabilities, refused (:func:`checked_prior`)
    unless a distribution on the permissible actions."""
    prior = np.asarray(policy.probabilities(obs, mask), dtype=np.float64)
    checked_prior(prior, mask, policy)
    return prior


def proposal_of(probs: FloatArray) -> int:
    """The action proposed by ``probs``: its ``argmax``, the first maximum (as ``np.argmax``).

    >>> proposal_of(np.array([0.2, 0.4, 0.4, 0.0]))
    1
    """
    values = probs.tolist()
    return values.index(max(values))  # type: ignore[no-any-return]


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
        """``argmax`` of :attr:`probs` (:func:`proposal_of`)."""
        return proposal_of(self.probs)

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
