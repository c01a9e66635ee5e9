"""The record of one protocol step: what the per-step loop produces and the buffer keeps.

The per-step protocol (:mod:`shared_autonomy.session`, Algorithms 1 and 2) emits one
:class:`Transition` per executed or overridden action; the shared rollout buffer
(:mod:`shared_autonomy.buffer`) stores them and the shared PPO (:mod:`shared_autonomy.sppo`)
learns from them; the study database stores every field.

An override is a step of its own: the overridden action from ``s`` is recorded with its
penalty and ``next_obs == obs`` (the world returned to ``s``), followed by the action that
was executed instead from the same ``s``.

>>> Source.parse("next-best"), Source.HUMAN.is_human_in_the_loop
(<Source.NEXT_BEST: 'next_best'>, True)
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np
from numpy.typing import NDArray

from shared_autonomy.errors import ConfigError


class Source(StrEnum):
    """Who chose the action of a transition."""

    AUTONOMY = "autonomy"
    """``argmax`` of the base policy π0."""
    SHFT = "shft"
    """``argmax`` of the short-horizon posterior π_sh (Eq. 1)."""
    ASSISTED = "assisted"
    """``argmax`` of another arbitration's distribution (blending, hindsight, copilot)."""
    HUMAN = "human"
    """The human's direct action after an override (an expert sample, behaviour prob. 1)."""
    NEXT_BEST = "next_best"
    """The next action of ``argsort(−probs)`` after an override without a direct action."""
    OVERRIDDEN = "overridden"
    """An action the human overrode: the world returned to ``s``."""

    @property
    def is_human_in_the_loop(self) -> bool:
        """True for samples the human shaped (the buffer keeps those of them that carry a
        human signal: a rating, an override or the person's own action)."""
        return self is not Source.AUTONOMY

    @classmethod
    def parse(cls, text: str) -> Source:
        try:
            return cls(text.strip().lower().replace("-", "_"))
        except ValueError:
            raise ConfigError(
                f"source {text!r} is not one of: {', '.join(s.value for s in cls)}"
            ) from None


@dataclass(frozen=True, eq=False, kw_only=True)
class Transition:
    """One protocol step, with every reward term kept separately (paper Eq. 4).

    Built by keyword only: sixteen fields in a row are a trap for the next reader."""

    obs: NDArray[np.float32]
    """Encoded state ``s`` the decision was taken in."""
    mask: NDArray[np.bool_]
    """Permissible actions at ``s``."""
    probs: NDArray[np.float64]
    """Probabilities shown to the operator at ``s`` (π0, or π_sh when SHFT is active)."""
    action: int
    """The action this transition records (executed, or overridden)."""
    source: Source
    behaviour_prob: float
    """Probability of ``action`` under the behaviour that chose it: ``probs[action]`` for
    autonomy/SHFT and for an overridden first proposal, 1 for a human direct action, and for
    a next best (executed, or overridden in its turn) the probability renormalised over the
    actions not yet overridden at ``s``."""
    r1: float
    r2: float
    r3: float
    r4: float
    reward: float
    """``R = cᵀ [R1, R2, R3, R4]`` with the experiment's live terms."""
    next_obs: NDArray[np.float32]
    terminated: bool
    truncated: bool
    lh_step: int = 0
    """The long-horizon step of the episode (0 the warm-up; one episode per LH step)."""
    step: int = 0
    """Index of the protocol step within the episode."""
    cell: tuple[int, int] = (0, 0)
    """The end-effector's cell ``[r, θ]`` at ``s``."""
    rating: int = 0
    """The operator's rating of this action (−1, 0, +1), recorded whether or not R3 is live."""
    override: bool = False
    """The operator overrode this action."""
    direct_action: int | None = None
    """The human's direct action at this step (at a plan's start or after an override)."""
    goal: tuple[int, int] | None = None
    """The inferred goal g* of the open short-horizon step (EXP-4 records it, EXP-5 aligns)."""
    prior: NDArray[np.float64] | None = None
    """π0 at ``s`` (differs from ``probs`` only when SHFT aligned the action)."""
    likelihood: NDArray[np.float64] | None = None
    """``p(g* | a, s)`` (Eq. 3) when SHFT aligned the action."""
    proposed_by: Source | None = None
    """For an overridden action: who had proposed it."""
    info: dict[str, object] = field(default_factory=dict)
    task_reward: float | None = None
    """``c1 · R1``: the part of :attr:`reward` the task gives; the rest, ``c2 R2 + c3 R3 +
    c4 R4``, is the human's judgement of this action. ``None``: all of it counts as task."""
