"""How a study is run with its participants, beyond the paper's protocol: the ``[procedure]``
section of a study file.

    [procedure]
    order = "latin"     # each participant's experiment order: "fixed" (the paper's) or a
                        # row of Williams' balanced Latin square, by enrolment
    gate = "participant"  # between episodes, wait until the participant presses Continue
                          # ("experimenter": until the experimenter's dashboard does)
    bars = false        # the participant's page shows the policy's probability bars
    practice = 3        # episodes of practice before the first experiment (real participants),
    practice_experiment = "EXP-5"   # with this experiment's channels; recorded, not analysed
    tlx = true          # the raw NASA-TLX after each experiment (real participants)
    comment = true      # a free-text comment after each experiment (real participants)

>>> ProcedureConfig().tlx, ProcedureConfig(comment=True).comment, ProcedureConfig().order
(False, True, 'fixed')
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from shared_autonomy.channels import get_experiment
from shared_autonomy.errors import ConfigError
from shared_autonomy.vocabulary import PRACTICE

__all__ = ["GATES", "ORDERS", "PRACTICE", "ProcedureConfig", "balanced_latin_square",
           "experiment_order"]  # fmt: skip


@dataclass(frozen=True, kw_only=True)
class ProcedureConfig:
    """What a real participant is asked besides the protocol and Table 3."""

    order: str = "fixed"
    """The experiment order per participant: ``fixed`` (as the study lists them, the paper's
    §6.4) or ``latin`` (:func:`experiment_order`)."""
    gate: str = "none"
    """Between two episodes of an experiment: ``none`` (the next begins at once) or
    ``participant`` (the console waits until Continue is pressed, on the page or the
    controller: time for the arm to home and the scene to be reset) or ``experimenter``
    (until the experimenter's dashboard presses Continue: the participant waits)."""
    practice: int = 0
    """Episodes of a practice block a real participant runs before the first experiment:
    recorded (as the run ``practice``), left out of the analysis; no questionnaire."""
    practice_experiment: str = "EXP-5"
    """The experiment whose channels the practice block uses (the paper's participants first
    "interacted with the system under non-experiment related conditions", §6.4)."""
    tlx: bool = False
    """Ask the raw NASA-TLX (six subscales 0..100) after each experiment."""
    comment: bool = False
    """Ask for a free-text comment (optional to fill) after each experiment."""
    bars: bool = False
    """Show the participant the policy's probability bars (the prior and, with SHFT, the
    posterior). Off by default: they tell which condition runs. The experimenter's dashboard
    always shows them."""

    def __post_init__(self) -> None:
        for name in ("tlx", "comment", "bars"):
            value = getattr(self, name)
            if not isinstance(value, bool):
                raise ConfigError(f"[procedure] field {name!r} = {value!r} must be true or false")
        count = self.practice
        if isinstance(count, bool) or not isinstance(count, int) or not 0 <= count <= 100:
            raise ConfigError(
                f"[procedure] field 'practice' = {count!r} must be a number of episodes 0..100"
            )
        try:
            get_experiment(self.practice_experiment)
        except ConfigError as error:
            raise ConfigError(f"[procedure] field 'practice_experiment': {error}") from None
        if self.gate not in GATES:
            raise ConfigError(
                f"[procedure] field 'gate' = {self.gate!r} must be one of {', '.join(GATES)}"
            )
        if self.order not in ORDERS:
            raise ConfigError(
                f"[procedure] field 'order' = {self.order!r} must be one of {', '.join(ORDERS)}"
            )


GATES = ("none", "participant", "experimenter")
"""Who lets the next episode begin (:attr:`ProcedureConfig.gate`)."""

ORDERS = ("fixed", "latin")
"""How the experiments are ordered per participant (:func:`experiment_order`)."""


def balanced_latin_square(n: int) -> list[list[int]]:
    """Williams' balanced Latin square of ``n`` conditions: every condition once in every
    position, and every condition immediately after every other equally often (first-order
    carry-over balanced). ``n`` rows for an even ``n``; for an odd ``n`` the ``n`` rows and
    their mirror images, ``2n`` rows (Williams 1949).

    >>> balanced_latin_square(4)
    [[0, 1, 3, 2], [1, 2, 0, 3], [2, 3, 1, 0], [3, 0, 2, 1]]
    >>> len(balanced_latin_square(5)), balanced_latin_square(5)[5]
    (10, [3, 2, 4, 1, 0])
    """
    if n < 1:
        raise ConfigError(f"a Latin square needs at least one condition, not {n}")
    first = [0]
    low, high = 1, n - 1
    for k in range(1, n):  # 0, 1, n−1, 2, n−2, …
        if k % 2:
            first.append(low)
            low += 1
        else:
            first.append(high)
            high -= 1
    rows = [[(c + r) % n for c in first] for r in range(n)]
    if n % 2:
        rows += [row[::-1] for row in rows]
    return rows


def experiment_order(experiments: Sequence[str], index: int, order: str) -> tuple[str, ...]:
    """The order participant ``index`` (0-based, in enrolment order) runs ``experiments`` in:
    as listed (``fixed``, the paper's), or row ``index`` of the balanced Latin square, cycling
    (``latin``; balanced when the participant count is a multiple of its rows).

    >>> experiment_order(["EXP-1", "EXP-2", "EXP-3", "EXP-4"], 1, "latin")
    ('EXP-2', 'EXP-3', 'EXP-1', 'EXP-4')
    """
    names = tuple(experiments)
    if order == "fixed":
        return names
    if order != "latin":
        raise ConfigError(f"[procedure] field 'order' = {order!r} must be one of {ORDERS}")
    rows = balanced_latin_square(len(names))
    return tuple(names[k] for k in rows[index % len(rows)])
