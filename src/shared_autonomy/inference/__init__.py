"""Block VII, short-horizon fine-tuning: Bayesian goal inference and the aligned posterior.

Paper §3.1 and Algorithm 1, lines 4–10. A direct human action ``aH`` at state ``s`` is
evidence about the human's intended goal among the goal space ``G`` (cells ``(r, θ)``):

* goal inference, Eq. 2: ``p(g | aH, s) ∝ exp(β · M(s ⊕ aH, g))`` for ``g ∈ G``, with ``M``
  the Manhattan distance ``|Δr| + |Δθ|`` between cells (the band has no wrap-around) and
  ``β ≤ 0``; the evidence is ``g* = argmax_g p(g | aH, s)``;
* likelihoods, Eq. 3: ``p(g* | a, s) ∝ exp(β · M(s ⊕ a, g*))``, normalised over the
  permissible actions ``a`` (those that stay inside the band), exactly 0 for the others;
* the aligned policy, Eq. 1: ``π_sh(a | g*, s) ∝ p(g* | a, s) · π0(a | s)``.

The §7.1 worked example (the paper prints the posterior as [0.589, 0.051, 0.36, 0], from
its prior before rounding to the three digits it shows):

>>> from shared_autonomy.env import load_layout
>>> step = explain_step(load_layout("paper"), (0, 0), 0, [(1, 1), (1, 0), (1, 4)],
...                     prior=[0.142, 0.673, 0.087, 0.098])
>>> step.goal, [round(p, 3) for p in step.likelihoods], [round(p, 3) for p in step.posterior]
((1, 1), [0.495, 0.009, 0.495, 0.0], [0.588, 0.051, 0.361, 0.0])
>>> step.action                       # L: the human's direction, although π0 preferred R
0

Tie rules, deterministic: ``g*`` is the *first* goal, in the order ``G`` was given, with the
highest probability (equal distances give bit-identical probabilities); the aligned action
is the first action code with the highest posterior.

The modules, one idea each:

* :mod:`~shared_autonomy.inference.config`: :class:`InferenceConfig` (β, the mode, the
  accumulated evidence) and :class:`DegeneratePosteriorWarning`;
* :mod:`~shared_autonomy.inference.checks`: the input checks at the public boundary;
* :mod:`~shared_autonomy.inference.batched`: the numpy maths on arrays of states
  (:func:`align`, :func:`goal_probabilities`, :func:`likelihoods`, :func:`posterior`, …);
* :mod:`~shared_autonomy.inference.one_state`: the same maths for one state in plain Python,
  the per-decision path (:func:`explain_step`); it gives bit-identical numbers to the numpy
  path because both read the Boltzmann weights of
  :mod:`~shared_autonomy.inference.weights` and add in the same order;
* :mod:`~shared_autonomy.inference.explanation`: the Figure-9 record :class:`Explanation`;
* :mod:`~shared_autonomy.inference.short_horizon`: the SH step of §3.3,
  :class:`ShortHorizonStep`, which opens at a direct human action, holds ``g*`` and
  recomputes the posterior at each new state, and closes at the next direct action, when
  ``g*`` is reached, or when ``g*`` leaves the goal space.

Beyond the paper, as options of :class:`InferenceConfig` (the paper's rule is the default):
``accumulate`` keeps a belief over goals across direct actions by recursive Bayes with a
goal-switch ``hazard`` (:func:`update_goal_belief`), and ``mode="marginal"`` replaces the
argmax evidence by the marginal ``Σ_g p(g | history) · p(g | a, s) · π0(a | s)``.
"""

from __future__ import annotations

from shared_autonomy.inference.batched import (
    Alignment,
    action_masks,
    align,
    goal_likelihoods,
    goal_probabilities,
    infer_goal,
    likelihoods,
    manhattan,
    mix_likelihoods,
    posterior,
    successor,
    update_goal_belief,
)
from shared_autonomy.inference.config import PAPER_BETA, DegeneratePosteriorWarning, InferenceConfig
from shared_autonomy.inference.explanation import Explanation
from shared_autonomy.inference.one_state import explain_step
from shared_autonomy.inference.short_horizon import CloseReason, ShortHorizonStep, StepAlignment

__all__ = [
    "PAPER_BETA",
    "Alignment",
    "CloseReason",
    "DegeneratePosteriorWarning",
    "Explanation",
    "InferenceConfig",
    "ShortHorizonStep",
    "StepAlignment",
    "action_masks",
    "align",
    "explain_step",
    "goal_likelihoods",
    "goal_probabilities",
    "infer_goal",
    "likelihoods",
    "manhattan",
    "mix_likelihoods",
    "posterior",
    "successor",
    "update_goal_belief",
]
