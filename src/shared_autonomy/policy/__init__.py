"""Block VI, the policy: a masked actor-critic, the base policy π0 of the paper (§3.2).

- :mod:`~shared_autonomy.policy.network`: :class:`PolicyConfig` (2 × 64, tanh, softmax at
  temperature 5 over the permissible actions) and :class:`Policy`, with a torch path to train
  and a numpy path to decide;
- :mod:`~shared_autonomy.policy.checkpoint`: the checkpoint file (weights as arrays,
  architecture, names, format version and the sha256 of the weights in a JSON header; loading
  checks the version and the hash and executes nothing), on the explicit archives of
  :mod:`~shared_autonomy.policy.archive`;
- :mod:`~shared_autonomy.policy.sb3`: Stable-Baselines3 ``PPO`` / sb3-contrib ``MaskablePPO``
  models as a policy (:meth:`Policy.from_sb3`, optional extra ``sb3``);
- :mod:`~shared_autonomy.policy.shipped`: the shipped base policies
  (:func:`load_base_policy`) and the base policy a study starts from.

>>> import numpy as np
>>> policy = Policy(obs_dim=47, seed=0)
>>> obs = np.zeros(47, dtype=np.float32)
>>> probs = policy.probabilities(obs, np.array([True, True, True, False]))
>>> probs.shape, float(probs[3]), bool(abs(probs.sum() - 1.0) < 1e-12)
((4,), 0.0, True)
"""

from shared_autonomy.policy.archive import CheckpointError
from shared_autonomy.policy.checkpoint import CHECKPOINT_FORMAT, CHECKPOINT_VERSION
from shared_autonomy.policy.network import (
    ActorCritic,
    FloatArray,
    Policy,
    PolicyConfig,
    masked_log_softmax,
)
from shared_autonomy.policy.shipped import SHIPPED_POLICIES, load_base_policy

__all__ = [
    "CHECKPOINT_FORMAT",
    "CHECKPOINT_VERSION",
    "SHIPPED_POLICIES",
    "ActorCritic",
    "CheckpointError",
    "FloatArray",
    "Policy",
    "PolicyConfig",
    "load_base_policy",
    "masked_log_softmax",
]
