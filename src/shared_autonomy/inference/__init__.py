"""Block VII, short-horizon fine-tuning (moved into a package; split by idea next)."""

from __future__ import annotations

from shared_autonomy.inference.batched import (
    PAPER_BETA,
    Alignment,
    CloseReason,
    DegeneratePosteriorWarning,
    Explanation,
    InferenceConfig,
    ShortHorizonStep,
    StepAlignment,
    action_masks,
    align,
    explain_step,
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
