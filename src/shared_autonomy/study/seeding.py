"""Where every random draw of a study comes from: seeds derived from the study seed and the
place of the draw (participant, experiment, episode, purpose), and the keys of real people."""

from __future__ import annotations

import zlib
from dataclasses import dataclass

import numpy as np

from shared_autonomy.errors import ConfigError
from shared_autonomy.operators.base import Operator

_PURPOSES = {"episode": 0, "sppo": 1, "questionnaire": 2, "bias": 3}


def derive_seed(
    study_seed: int, participant: int, experiment: int, episode: int, purpose: str
) -> int:
    """A 31-bit seed for one draw, from the study seed and where the draw happens."""
    sequence = np.random.SeedSequence(
        [study_seed, participant, experiment, episode, _PURPOSES[purpose]]
    )
    return int(sequence.generate_state(1, dtype=np.uint32)[0] >> 1)


#: Participant keys of human participants start here, above any simulated index.
HUMAN_KEY_BASE = 1 << 32


@dataclass(frozen=True)
class HumanParticipant:
    """A real person: their operator is the console (:mod:`shared_autonomy.console`)."""

    name: str
    key: int
    """Participant key the episode seeds derive from (:func:`human_key` of the name)."""

    def operator(self) -> Operator:
        raise ConfigError(
            f"participant {self.name!r} is a person: execute_run needs operator= (the console's "
            "WebOperator; `shared-autonomy serve` passes it)"
        )


def human_key(name: str) -> int:
    """The participant key of a human participant: stable per name, apart from simulated ones.

    >>> human_key("H01") == human_key("H01") >= HUMAN_KEY_BASE
    True
    """
    return HUMAN_KEY_BASE + zlib.crc32(name.encode("utf-8"))
