"""Policy blending (Dragan & Srinivasa, "A policy-blending formalism for shared control",
IJRR 2013).

The robot predicts the user's goal, then arbitrates between the user's input ``u`` and its own
prediction ``P`` with an arbitration level ``α`` that grows with the confidence of the goal
prediction: ``a = α P + (1 − α) u``. Their arbitration function is a linear ramp of confidence
("timid" to "aggressive" by its slope), clipped to ``[0, α_max]``.

Adapted to discrete task-level actions and this protocol:

- the *prediction* ``ĝ`` is the most probable goal of ``p(g | history)``, the Boltzmann goal
  inference (Eq. 2, :mod:`shared_autonomy.inference`) of the latest direct action (of every one
  so far, by recursive Bayes, with ``[inference] accumulate = true``), and
  ``P(· | s)`` is the optimal action toward ``ĝ`` (:class:`~.values.GoalValues`; ties shared);
- the *confidence* is ``p(ĝ | history)``;
- the *user's input* ``u`` is a one-hot on the direct action the person gave at this step; at a
  step without one (the person does not steer every step here, as a joystick user does) the
  user's side is π0, the autonomy's own reading of the person (it has their latest action in
  its input), so that there ``α = 0`` is exactly the protocol without assistance; at a step
  with one, ``α = 0`` follows the person's command, as the formalism's user input, and the
  proposal is recorded as ``assisted`` (its distribution is not π0's);
- the blend is a mixture of distributions, ``α P + (1 − α) u``, whose ``argmax`` is proposed
  (with the small π0 floor of :func:`~.base.with_floor`).
"""

from __future__ import annotations

from dataclasses import dataclass

from shared_autonomy.arbitration.base import (
    Arbitrated,
    Situation,
    most_probable,
    one_hot,
    with_floor,
)
from shared_autonomy.arbitration.values import GoalValues
from shared_autonomy.errors import ConfigError
from shared_autonomy.inference import InferenceConfig


@dataclass(frozen=True)
class BlendConfig:
    """The linear arbitration ramp ``α(c) = α_max · clip((c − c_low) / (c_high − c_low), 0, 1)``.

    Dragan & Srinivasa give the ramp's form, not universal numbers; these defaults are ours: no
    assistance while the prediction is no better than a coin between two goals, full assistance
    once it is certain.
    """

    confidence_low: float = 0.5
    confidence_high: float = 1.0
    alpha_max: float = 1.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.confidence_low < self.confidence_high <= 1.0:
            raise ConfigError(
                f"arbitration 'blend': confidence_low = {self.confidence_low} and confidence_high "
                f"= {self.confidence_high} must satisfy 0 <= low < high <= 1"
            )
        if not 0.0 <= self.alpha_max <= 1.0:
            raise ConfigError(
                f"arbitration 'blend': alpha_max = {self.alpha_max} must be in [0, 1]"
            )

    def alpha(self, confidence: float) -> float:
        """The arbitration level at ``confidence``."""
        ramp = (confidence - self.confidence_low) / (self.confidence_high - self.confidence_low)
        return self.alpha_max * min(1.0, max(0.0, ramp))


class PolicyBlending:
    """``α(confidence) · P(ĝ) + (1 − α) · u``."""

    name = "blend"
    inference: InferenceConfig | None = None

    def __init__(self, values: GoalValues, config: BlendConfig | None = None) -> None:
        self.values = values
        self.config = config or BlendConfig()

    def arbitrate(self, situation: Situation) -> Arbitrated:
        s = situation
        commanded = s.human_action is not None  # the user's side is then not π0
        user = one_hot(s.human_action) if s.human_action is not None else s.prior.tolist()
        if not s.shft.belief:  # no direct action yet: nothing to predict from
            return Arbitrated(with_floor(user, s), assisted=commanded)
        belief = s.belief()
        goal = most_probable(belief)
        if goal == s.cell:
            return Arbitrated(with_floor(user, s), goal=goal, assisted=commanded)
        alpha = self.config.alpha(belief[goal])
        toward = self.values.best(s.cell, goal)
        blended = [alpha * p + (1.0 - alpha) * u for p, u in zip(toward, user, strict=True)]
        return Arbitrated(with_floor(blended, s), goal=goal, assisted=alpha > 0.0 or commanded)
