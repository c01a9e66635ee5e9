"""Block I, the human: one protocol that every operator implements.

The per-step protocol (:class:`~shared_autonomy.session.Session`) shows the operator a
:class:`~shared_autonomy.channels.Prompt` at each moment it may act and takes back
:class:`~shared_autonomy.channels.Signals`. A simulated participant, a scripted test
operator and a person in the browser console are interchangeable.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Protocol, runtime_checkable

from shared_autonomy.channels import Prompt, Signals
from shared_autonomy.errors import SharedAutonomyError


@dataclass(frozen=True)
class EpisodeStart:
    """What an operator is told when an episode begins."""

    experiment: str
    lh_step: int
    """The episode's long-horizon step (0 the warm-up; one episode per LH step)."""
    seed: int
    """Seed of this episode's draws (derived from study, participant, experiment, LH step)."""
    objects: tuple[tuple[int, int], ...]
    """The layout's object cells, in layout order."""
    storage: tuple[int, int]


class OperatorGone(SharedAutonomyError):
    """Raised by an operator's ``respond`` when it can no longer answer (the console was shut
    down): the run stops where it is. The step that asked is undone in the records; the robot
    is left where it is (the next episode homes it)."""


@runtime_checkable
class Operator(Protocol):
    """A human (or a model of one) at the controller."""

    def begin_episode(self, start: EpisodeStart) -> None:
        """Called before the first prompt of an episode."""

    def respond(self, prompt: Prompt) -> Signals:
        """Answer one prompt with the signals sent on the open channels (or none)."""

    def end_episode(self, success: bool) -> None:
        """Called after the last step of an episode."""


class EpisodeInterrupted(SharedAutonomyError):
    """Raised by an operator's ``respond`` to stop the episode under way (the experimenter's
    dashboard does, :class:`~shared_autonomy.console.WebOperator`): the protocol step that
    asked is undone as a refused signal is, and the run then

    - ``replay``: discards the episode's records and plays it again from its first step, with
      the same seed (as a resumed run replays a half-written episode);
    - ``end``: ends the episode after its last executed step, as the step limit would, and
      keeps it, marked ended by the experimenter (the long-horizon update runs on it).
    """

    def __init__(self, kind: Literal["replay", "end"], reason: str = "") -> None:
        super().__init__(reason or f"the episode was interrupted ({kind})")
        self.kind = kind


@runtime_checkable
class Pausable(Protocol):
    """An operator whose answers can be paused (the console's): the time a prompt stayed
    open while paused is not part of the person's decision time."""

    def paused_s(self) -> float:
        """Seconds spent paused so far (monotonic, cumulative)."""


@runtime_checkable
class ShowsPlan(Protocol):
    """An operator that shows the person the autonomy's plan with each proposal (the
    console's, when ``shows_plan`` is true): the session then puts it in the prompt
    (:attr:`~shared_autonomy.channels.Prompt.plan`, :mod:`~shared_autonomy.session.plan`).
    Others, the simulated operators among them, are not given one (it costs a few policy
    evaluations a proposal)."""

    shows_plan: bool
