"""How a study is run with its participants, beyond the paper's protocol: the ``[procedure]``
section of a study file.

    [procedure]
    tlx = true          # the raw NASA-TLX after each experiment (real participants)
    comment = true      # a free-text comment after each experiment (real participants)

>>> ProcedureConfig().tlx, ProcedureConfig(comment=True).comment
(False, True)
"""

from __future__ import annotations

from dataclasses import dataclass

from shared_autonomy.errors import ConfigError


@dataclass(frozen=True)
class ProcedureConfig:
    """What a real participant is asked besides the protocol and Table 3."""

    tlx: bool = False
    """Ask the raw NASA-TLX (six subscales 0..100) after each experiment."""
    comment: bool = False
    """Ask for a free-text comment (optional to fill) after each experiment."""

    def __post_init__(self) -> None:
        for name in ("tlx", "comment"):
            value = getattr(self, name)
            if not isinstance(value, bool):
                raise ConfigError(f"[procedure] field {name!r} = {value!r} must be true or false")
