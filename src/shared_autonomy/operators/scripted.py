"""An operator that answers from a fixed list: for tests and for replaying a recorded session."""

from __future__ import annotations

from collections.abc import Iterable

from shared_autonomy.channels import Moment, Prompt, Signals
from shared_autonomy.operators.base import EpisodeStart


class ScriptedOperator:
    """Answers each prompt with the next entry of ``script``, then with no input.

    ``script`` entries are :class:`Signals`; with ``moments`` given, only prompts of those
    moments consume entries (others get no input). Every prompt seen is kept in
    :attr:`prompts`.

    >>> op = ScriptedOperator([Signals(rating=1), Signals(override=True)])
    >>> op.respond_count
    0
    """

    def __init__(
        self, script: Iterable[Signals] = (), moments: Iterable[Moment] | None = None
    ) -> None:
        self.script = list(script)
        self.moments = None if moments is None else set(moments)
        self.prompts: list[Prompt] = []
        self.respond_count = 0

    def begin_episode(self, start: EpisodeStart) -> None:
        self.start = start

    def respond(self, prompt: Prompt) -> Signals:
        self.prompts.append(prompt)
        if self.moments is not None and prompt.moment not in self.moments:
            return Signals()
        self.respond_count += 1
        return self.script.pop(0) if self.script else Signals()

    def end_episode(self, success: bool) -> None:
        self.success = success
