"""Block I, the human: one protocol that every operator implements.

The per-step protocol (:class:`~shared_autonomy.session.Session`) shows the operator a
:class:`~shared_autonomy.channels.Prompt` at each moment it may act and takes back
:class:`~shared_autonomy.channels.Signals`. A simulated participant, a scripted test
operator and a person in the browser console are interchangeable.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from shared_autonomy.channels import Prompt, Signals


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


@runtime_checkable
class Operator(Protocol):
    """A human (or a model of one) at the controller."""

    def begin_episode(self, start: EpisodeStart) -> None:
        """Called before the first prompt of an episode."""

    def respond(self, prompt: Prompt) -> Signals:
        """Answer one prompt with the signals sent on the open channels (or none)."""

    def end_episode(self, success: bool) -> None:
        """Called after the last step of an episode."""
