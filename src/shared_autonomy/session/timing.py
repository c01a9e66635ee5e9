"""Response times: when each prompt was shown and how long the operator took to answer it.

The session times every prompt around the operator's ``respond`` (monotonic clock; the wall
clock only stamps when it was shown) and attaches to each record the time of the prompt that
produced it: the proposal for an executed or overridden action, the after-override prompt for
the human's own action. The time of a plan-start prompt (EXP-4, EXP-5) goes with the first
record of its step. For a person at the console this is the decision time, an HRI measure of
its own; the study database keeps it for real participants (a simulated operator's is not a
decision time, and is not stored). Time the study spent paused while the prompt was open (the
experimenter's dashboard) is not part of the decision time.

>>> clock = PromptClock()
>>> answer, time = clock.timed(lambda: "Good")
>>> answer, time.decision_s >= 0, time.shown_s >= 0
('Good', True, True)
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TypeVar

T = TypeVar("T")


@dataclass(frozen=True)
class PromptTime:
    """When one prompt was shown and answered."""

    shown_wall: float
    """Wall-clock time the prompt was shown, s since the Unix epoch (UTC)."""
    shown_s: float
    """Monotonic time it was shown, s since the episode began."""
    decision_s: float
    """From shown to answered, s (monotonic)."""
    plan_decision_s: float | None = None
    """The decision time of the plan-start prompt that opened this record's step, if any."""


class PromptClock:
    """Times prompts against the episode's start (:meth:`restart` at each reset).

    ``monotonic`` and ``wall`` are the clocks it reads (:func:`time.monotonic` and
    :func:`time.time`; another pair in tests, to time by hand)."""

    def __init__(
        self,
        monotonic: Callable[[], float] = time.monotonic,
        wall: Callable[[], float] = time.time,
    ) -> None:
        self._monotonic, self._wall = monotonic, wall
        self.origin = monotonic()

    def restart(self) -> None:
        self.origin = self._monotonic()

    def timed(
        self, respond: Callable[[], T], paused: Callable[[], float] | None = None
    ) -> tuple[T, PromptTime]:
        """``respond()`` and the time it took, less the time ``paused()`` (cumulative seconds
        paused, if given) grew meanwhile.

        Shown at 5 s, answered at 12 s, with the study paused 0.5 s of it (2.0 s paused
        before, 2.5 s after): a decision time of 6.5 s, shown 5 s after the episode began.

        >>> ticks, pauses = iter([0.0, 5.0, 12.0]), iter([2.0, 2.5])
        >>> clock = PromptClock(monotonic=lambda: next(ticks), wall=lambda: 1e9)
        >>> _, time = clock.timed(lambda: None, paused=lambda: next(pauses))
        >>> time.shown_s, time.decision_s, time.shown_wall
        (5.0, 6.5, 1000000000.0)
        """
        wall, shown = self._wall(), self._monotonic()
        before = paused() if paused is not None else 0.0
        answer = respond()
        taken = self._monotonic() - shown
        if paused is not None:
            taken = max(0.0, taken - (paused() - before))
        return answer, PromptTime(wall, shown - self.origin, taken)
