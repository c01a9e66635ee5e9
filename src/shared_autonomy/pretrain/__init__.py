"""Pre-training of the base policy π0 by PPO on the batched cell world (paper §3.2, §7.1).

The same actor-critic the study fine-tunes (:class:`~shared_autonomy.policy.Policy`) is
trained by a plain PPO loop in torch on :class:`~shared_autonomy.env.FellerBuncherVectorEnv`
(all copies stepped in one numpy operation, random start cells for coverage), with a
vectorised model of operators in the loop so that π0 learns to read the human-action part
of its observation.

Operator model (pre-training only; the study's per-participant operators live in
:mod:`shared_autonomy.operators`)
    Each copy has a hidden target goal. At the start of every plan (episode start, and after
    each unload) the target is drawn uniformly from the goal space G; when the target leaves
    G (its object was grabbed, or the end-effector filled up) it is redrawn from G at once
    (with capacity 1: the storage). At a plan start the operator gives, with probability
    ``plan_start_prob``, a direct action toward its target (uniform among the actions that
    shorten the step distance), and at any other step with probability ``step_prob``. The
    action is written into the observation (``set_human_actions``) before the autonomy
    acts, and at those steps the reward adds the paper's ``c2 · R2`` (Eq. 4), with
    ``R2 = −|e|``, ``e`` the normalised deviation of the autonomy's action from the
    human's: 0 same, 0.5 perpendicular, 1 opposite.

"Solved"
    The greedy policy (``argmax π0``, no human input) from the layout's start reaches, as
    the mean task return R1 over ``eval_episodes`` = 100 evaluation episodes, 95 % of the
    planner's optimal return (:func:`shared_autonomy.planner.optimal_return`).

Sub-optimal variant (``degrade``)
    The paper fine-tunes "a pre-trained, intentionally sub-optimal model" (§7.1). With
    ``degrade = f`` training stops at the first evaluation whose greedy return reaches
    ``f`` × optimal, instead of using the whole budget. The greedy return from the start
    jumps (a deterministic policy either loops or completes the task), so that first
    policy may already finish well from the start; what the early stop leaves sub-optimal
    is the rest: soft probabilities, and optimal actions in fewer task states off the
    nominal path (:func:`optimal_agreement`), which the long-horizon updates can improve.
    Same seed → the same run up to that point. (The shipped π0 is made by the rule of
    :mod:`shared_autonomy.suboptimal` instead: it agrees with the planner in 32 % of the task
    states, the ``solved`` variant in 73 %.)

>>> from shared_autonomy.pretrain import PretrainConfig, pretrain
>>> config = PretrainConfig(total_steps=2048, num_envs=16, rollout_steps=32, seed=0)
>>> result = pretrain(config)
>>> result.env_steps, result.policy.encoder_name, result.optimal_return > 3.5
(2048, 'paper', True)
"""

from shared_autonomy.pretrain.config import OperatorModelConfig, PretrainConfig
from shared_autonomy.pretrain.evaluation import (
    Evaluation,
    PretrainResult,
    evaluate_greedy,
    optimal_agreement,
)
from shared_autonomy.pretrain.operators import VectorOperatorModel
from shared_autonomy.pretrain.trainer import Rollout, pretrain
from shared_autonomy.pretrain.wrappers import NoopOnInvalidAction

__all__ = [
    "Evaluation",
    "NoopOnInvalidAction",
    "OperatorModelConfig",
    "PretrainConfig",
    "PretrainResult",
    "Rollout",
    "VectorOperatorModel",
    "evaluate_greedy",
    "optimal_agreement",
    "pretrain",
]
