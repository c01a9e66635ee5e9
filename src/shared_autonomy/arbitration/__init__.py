"""Arbitration: how the autonomy's proposal is made from π0 and the human's inputs (Block VII and
its alternatives).

- :mod:`.base`: the interface (:class:`Situation` in, :class:`Arbitrated` out; :class:`Learns`
  for a rule that learns across episodes), ``none``;
- :mod:`.adapting`: the paper's policy adapting by SHFT (Eqs. 1–3);
- :mod:`.blend`: policy blending (Dragan & Srinivasa, IJRR 2013);
- :mod:`.hindsight`: hindsight optimisation (Javdani et al., RSS 2015 / IJRR 2018);
- :mod:`.copilot`: the Q-threshold copilot (Reddy, Dragan & Levine, RSS 2018);
- :mod:`.values`: the planner's task values they read; :mod:`.registry`: names and settings.
"""

from shared_autonomy.arbitration.adapting import Adapting, AdaptingMarginal, AdaptingMarginalConfig
from shared_autonomy.arbitration.base import (
    Arbitrated,
    Arbitration,
    Learns,
    NoArbitration,
    Situation,
    learned_of,
    make_arbitration,
    restore_learned,
)
from shared_autonomy.arbitration.blend import BlendConfig, PolicyBlending
from shared_autonomy.arbitration.copilot import CopilotConfig, QThresholdCopilot
from shared_autonomy.arbitration.hindsight import HindsightConfig, HindsightOptimisation
from shared_autonomy.arbitration.registry import ARBITRATIONS, settings_of

__all__ = [
    "ARBITRATIONS",
    "Adapting",
    "AdaptingMarginal",
    "AdaptingMarginalConfig",
    "Arbitrated",
    "Arbitration",
    "BlendConfig",
    "CopilotConfig",
    "HindsightConfig",
    "HindsightOptimisation",
    "Learns",
    "NoArbitration",
    "PolicyBlending",
    "QThresholdCopilot",
    "Situation",
    "learned_of",
    "make_arbitration",
    "restore_learned",
    "settings_of",
]
