"""Block I, the human: the operator protocol and its implementations.

- :class:`Operator` — the protocol (``begin_episode``, ``respond``, ``end_episode``);
- :class:`ScriptedOperator` — answers from a fixed list (tests, replays);
- :class:`SimulatedOperator` — a model participant with hidden intent (:class:`OperatorParams`);
- :func:`draw_population` — N participants from one seed.
"""

from shared_autonomy.operators.base import (
    EpisodeInterrupted,
    EpisodeStart,
    Operator,
    OperatorGone,
    Pausable,
)
from shared_autonomy.operators.population import (
    Participant,
    PopulationConfig,
    draw_population,
)
from shared_autonomy.operators.scripted import ScriptedOperator
from shared_autonomy.operators.simulated import OperatorParams, SimulatedOperator

__all__ = [
    "EpisodeInterrupted",
    "EpisodeStart",
    "Operator",
    "OperatorGone",
    "OperatorParams",
    "Participant",
    "Pausable",
    "PopulationConfig",
    "ScriptedOperator",
    "SimulatedOperator",
    "draw_population",
]
