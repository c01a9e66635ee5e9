"""The person in the browser as an :class:`~shared_autonomy.operators.Operator`.

:class:`WebOperator` is the bridge between two threads. The study runner's thread calls the
Operator protocol (``begin_episode``, ``respond``, ``end_episode``) and
:meth:`WebOperator.ask_questionnaire`, and blocks in them until the page answers; the web
server's thread calls :meth:`WebOperator.submit` and :meth:`WebOperator.submit_questionnaire`
with what the page sent, which validate it against the open prompt *before* anything moves
(``channels.check_signals`` and the prompt's permissible-action mask) and return the reason
of a refusal, while the runner waits on. Every change of the console's state is pushed to
the subscribers as a JSON-ready snapshot (:meth:`WebOperator.snapshot`), in order.

The experimenter's dashboard acts through :meth:`WebOperator.pause`, :meth:`~WebOperator.resume`,
:meth:`~WebOperator.replay_episode`, :meth:`~WebOperator.end_episode_now` and
:meth:`~WebOperator.proceed` (``by="experimenter"``); the participant's page is sent
:func:`~shared_autonomy.console.page_state.blinded` snapshots.

Because the runner is blocked in ``respond`` while nobody answers, a reload or a dropped
connection loses nothing: the reconnecting page gets the same open prompt (same id, same
step), and an answer to a prompt that is no longer open is refused, so nothing is doubled.

>>> from shared_autonomy.env import load_layout
>>> op = WebOperator(load_layout("lab"), participant="H01")
>>> op.snapshot()["phase"], op.submit(1, Signals())
('starting', 'no prompt is open (the console is starting)')
"""

from __future__ import annotations

import queue
import secrets
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import asdict, replace
from typing import Any

from shared_autonomy.channels import (
    ExperimentConfig,
    Prompt,
    SignalRefused,
    Signals,
    get_experiment,
    require,
)
from shared_autonomy.env.layout import Layout
from shared_autonomy.operators.base import EpisodeInterrupted, EpisodeStart, OperatorGone
from shared_autonomy.study.procedure import ProcedureConfig
from shared_autonomy.study.questionnaire import ITEMS, SCALE
from shared_autonomy.study.workload import TLX_SCALES, Answers, check_comment, check_tlx

from .page_state import (
    Counters,
    RunInfo,
    Snapshot,
    cell,
    describe,
    experiment_state,
    initial_world,
    instruction,
    layout_state,
    prompt_state,
    prompt_world,
    proposal_state,
    public_message,
    questionnaire_state,
)
from .protocol import BUTTONS, ButtonState, button_states, compose

__all__ = ["PHASES", "ConsoleClosed", "Counters", "Listener", "RunInfo", "Snapshot", "WebOperator"]

Listener = Callable[[Snapshot], None]
"""An operator subscriber: called with every new snapshot, in order."""

#: Phases of the console (``snapshot()["phase"]``).
PHASES = (
    "starting",  # the study is being opened
    "running",  # an episode is under way, the robot is deciding
    "prompt",  # a prompt is open: the participant's turn
    "learning",  # the long-horizon update runs between episodes
    "gate",  # between episodes: waiting for Continue before the next one begins
    "questionnaire",  # the Table-3 items after an experiment
    "report",  # the analysis report is being written
    "done",  # every run of the participant is complete
    "error",  # the runner stopped on an error (message says which)
    "closed",  # the console was shut down
)


PAUSED = "the study is paused by the experimenter: please wait until it resumes"
"""Why every answer is refused while paused."""

_INTERRUPT = Signals()
"""Put in the answer queue to wake a waiting ``respond`` for the experimenter's interrupt
(compared by identity: a Continue from the page is another object)."""


def _interrupted(kind: str) -> EpisodeInterrupted:
    """The exception that carries out the experimenter's ``replay`` or ``end``."""
    if kind == "replay":
        return EpisodeInterrupted("replay", "the experimenter replays the episode")
    return EpisodeInterrupted("end", "the experimenter ended the episode")


class ConsoleClosed(OperatorGone):
    """The console was shut down while the runner waited for the participant."""


class WebOperator:
    """An operator whose answers come from the browser console.

    Args:
        layout: the world the participant sees (drawn by the page).
        participant: the participant's name (shown on the page).
        poll_s: how often a waiting ``respond`` checks whether the console was closed.
        procedure: what the questionnaire asks besides Table 3 (NASA-TLX, a comment).
    """

    shows_plan = True
    """The page draws the autonomy's plan with each proposal (the session computes it)."""

    def __init__(
        self,
        layout: Layout,
        participant: str = "",
        poll_s: float = 0.25,
        procedure: ProcedureConfig | None = None,
    ) -> None:
        self.layout = layout
        self.participant = participant
        self.poll_s = poll_s
        self.procedure = procedure or ProcedureConfig()
        self._lock = threading.Lock()
        self._answers: queue.Queue[Signals | None] = queue.Queue()
        self._scores: queue.Queue[Answers | None] = queue.Queue()
        self._gates: queue.Queue[bool | None] = queue.Queue()
        self._listeners: list[Listener] = []
        self._version = 0
        self._boot = secrets.token_hex(8)
        """This console's process: a restarted one counts versions from 0 again, so a page
        compares versions only within one boot (it dropped every state of the new one)."""
        self._phase = "starting"
        self._message = "the console is starting"
        self._notice = ""
        self._replays: set[int] = set()
        self._closed = False
        self._prompt: Prompt | None = None
        self._prompt_id = 0
        self._experiment: ExperimentConfig | None = None
        self._run: RunInfo | None = None
        self._lh_step: int | None = None
        self._world = initial_world(self.layout)
        self._counters = Counters()
        self._kept = Counters()
        """The counters at the end of the last completed protocol step: an End drops the
        step under way (its answers are not stored), and the pages show what is kept."""
        self._questionnaire: RunInfo | None = None
        self._report: str | None = None
        self._last: str = ""
        self._in_episode = False
        self._interrupt: str | None = None
        """``replay`` or ``end``: what the experimenter asked of the episode under way."""
        self._restarted: set[int] = set()
        """LH steps the experimenter replays (the page says so when each begins again)."""
        self._resuming = False
        """The console serves a participant who has episodes already (it was restarted): with
        a gate, the first episode it begins waits for Continue (:meth:`expect_resume`)."""
        self._paused_since: float | None = None
        self._paused_total = 0.0

    # ------------------------------------------------------------------ subscribers

    def subscribe(self, listener: Listener) -> None:
        """Call ``listener(snapshot)`` after every change, in order, from the changing thread.

        The listener runs under the operator's lock: it must not block (the console's server
        hands the snapshot to its event loop and returns).
        """
        with self._lock:
            self._listeners.append(listener)

    def _changed(self) -> None:
        """Bump the version and tell the subscribers; the caller holds the lock."""
        self._version += 1
        snapshot = self._snapshot()
        for listener in self._listeners:
            listener(snapshot)

    # ------------------------------------------------------------------ Operator protocol

    def begin_episode(self, start: EpisodeStart) -> None:
        with self._lock:
            restarted = start.lh_step in self._restarted
            self._restarted.discard(start.lh_step)
            resuming, self._resuming = self._resuming, False
            replayed = start.lh_step in self._replays
        # The scene is reset before a replay, and before the first episode after a restart
        # (the robot may move before the first question).
        if (restarted or resuming) and self.procedure.gate != "none":
            episode = f"Episode {start.lh_step + 1}"
            if restarted or replayed:
                what = f"{episode} starts again from its first step. "
            else:
                what = f"The study continues with {episode.lower()}. "
            self._await_gate(
                what
                + (
                    "Press Continue when the scene is reset."
                    if self.procedure.gate == "participant"
                    else "The experimenter starts it when the scene is reset."
                )
            )
        with self._lock:
            self._experiment = get_experiment(start.experiment)
            self._lh_step = start.lh_step
            self._counters = Counters()
            self._kept = Counters()
            self._world = initial_world(self.layout)
            self._prompt = None
            self._phase = "running"
            self._message = f"episode {start.lh_step + 1} begins: the robot is deciding"
            self._notice = ""
            self._in_episode = True
            self._interrupt = None
            if restarted:
                self._notice = (
                    f"Episode {start.lh_step + 1} starts again from its first step "
                    "(the experimenter restarted it)."
                )
            elif replayed:
                self._replays.discard(start.lh_step)
                self._notice = (
                    f"Episode {start.lh_step + 1} was interrupted when the console stopped: it "
                    "starts again from its first step, and its earlier steps are not kept."
                )
            self._changed()

    def respond(self, prompt: Prompt) -> Signals:
        """Show ``prompt`` and wait until the page sends signals it allows.

        Raises:
            ConsoleClosed: the console was shut down while waiting.
        """
        with self._lock:
            if self._closed:
                raise ConsoleClosed("the console was shut down")
            self._raise_interrupt()
            self._prompt_id += 1
            self._prompt = prompt
            self._world = prompt_world(prompt)
            self._phase = "prompt"
            self._message = instruction(prompt)
            self._changed()
        while True:
            try:
                answer = self._answers.get(timeout=self.poll_s)
            except queue.Empty:
                continue
            if answer is None:
                raise ConsoleClosed("the console was shut down while a prompt was open")
            if answer is _INTERRUPT:
                with self._lock:
                    self._raise_interrupt()
                continue
            return answer

    def _raise_interrupt(self) -> None:
        """Raise the interrupt the experimenter asked for, if any (the caller holds the lock)."""
        kind = self._interrupt
        if kind is None:
            return
        self._interrupt = None
        self._in_episode = False  # no second interrupt while this one is carried out
        if kind == "end":  # the step under way is not kept: nor are its answers' counts
            self._counters = replace(self._kept)
        while not self._answers.empty():
            self._answers.get_nowait()
        self._prompt = None
        self._changed()
        raise _interrupted(kind)

    def end_episode(self, success: bool) -> None:
        """The episode is over; a replay the experimenter asked during its last move is
        carried out now (:class:`~shared_autonomy.operators.base.EpisodeInterrupted`), an
        End is moot (the episode ended on its own)."""
        with self._lock:
            self._prompt = None
            self._in_episode = False
            pending, self._interrupt = self._interrupt, None
            if pending == "replay":
                self._changed()
                raise _interrupted(pending)
            self._notice = ""
            if success:  # every object is in storage and the end-effector unloaded there
                storage = cell(self.layout.storage)
                self._world = {
                    **self._world, "cell": storage, "carried": 0, "remaining": [], "mask": None,
                }  # no prompt at storage: no permissible-action mask to show  # fmt: skip
            outcome = "the task is done" if success else "the episode has ended"
            learning = self._run.learning if self._run is not None else True
            if learning:
                self._phase = "learning"
                self._message = f"episode {(self._lh_step or 0) + 1}: {outcome}. " + (
                    "The robot is learning from it…"
                )
            else:
                self._phase = "running"
                self._message = f"episode {(self._lh_step or 0) + 1}: {outcome}."
            self._changed()

    # ------------------------------------------------------------------ from the page

    def submit(self, prompt_id: int, signals: Signals) -> str | None:
        """Answer prompt ``prompt_id``; return the reason if refused (then nothing changed)."""
        with self._lock:
            if self._closed:
                return "the console is shutting down"
            prompt = self._prompt
            if prompt is None:
                return f"no prompt is open ({self._public_message()})"
            if self._paused_since is not None:
                return PAUSED
            if prompt_id != self._prompt_id:
                return (
                    f"prompt {prompt_id} is not the open one (prompt {self._prompt_id}): it was "
                    "answered already or is out of date; answer the prompt shown now"
                )
            try:
                require(signals, prompt.allowed, prompt.world, prompt.overridden)
            except SignalRefused as refused:
                return str(refused)
            self._counters.count(prompt, signals)
            if Counters.ends_step(prompt, signals):
                self._kept = replace(self._counters)
            self._last = describe(prompt, signals)
            self._prompt = None
            self._phase = "running"
            self._message = "the robot is acting"
            self._answers.put(signals)
            self._changed()
            return None

    def press(self, name: str) -> str | None:
        """A press of the controller's button ``name`` at the open prompt, composed into an
        answer exactly as the page composes its buttons (:func:`~.protocol.compose`: one press
        each for Good, Bad and Override) and submitted. Return the reason if refused (a button
        that is off now says why, as the page's hint does); then nothing changed. At the gate
        between episodes Continue lets the next one begin (:meth:`proceed`). A controller on
        ROS answers through this."""
        with self._lock:
            if self._closed:
                return "the console is shutting down"
            prompt, prompt_id = self._prompt, self._prompt_id
            if self._paused_since is not None:
                return PAUSED
            if prompt is None and self._phase == "gate" and name == "Continue":
                return self._proceed("participant")
            if prompt is None:
                return f"no prompt is open ({self._public_message()})"
            if name not in BUTTONS:
                return f"unknown button {name!r}; buttons: {', '.join(BUTTONS)}"
            state = button_states(prompt, self._experiment, self._public_message())[name]
            if not state.enabled:
                return f"{name} is off now: {state.hint}"
            signals = compose(name, prompt.moment, prompt.allowed.rating)
        return self.submit(prompt_id, signals)

    def wait_at_gate(self, done: int, episodes: int) -> None:
        """Between episodes (``[procedure] gate``): show that ``done`` of ``episodes`` are
        finished and wait until Continue is pressed (:meth:`proceed`).

        Raises:
            ConsoleClosed: the console was shut down while waiting.
        """
        self._await_gate(
            f"Episode {done} of {episodes} is done. Press Continue when the scene is reset "
            "and you are ready for the next one."
            if self.procedure.gate != "experimenter"
            else f"Episode {done} of {episodes} is done. The experimenter starts the next "
            "one when the scene is reset."
        )

    def _await_gate(self, message: str) -> None:
        with self._lock:
            if self._closed:
                raise ConsoleClosed("the console was shut down")
            while not self._gates.empty():  # a press before the gate opened does not count
                self._gates.get_nowait()
            self._prompt = None
            self._phase = "gate"
            self._message = message
            self._changed()
        while True:
            try:
                answer = self._gates.get(timeout=self.poll_s)
            except queue.Empty:
                continue
            if answer is None:
                raise ConsoleClosed("the console was shut down at the gate between episodes")
            return

    def proceed(self, by: str = "participant") -> str | None:
        """Let the next episode begin (the gate's Continue, pressed ``by`` the participant or
        the experimenter); the reason if nothing waits or ``by`` may not. With ``gate =
        "experimenter"`` only the experimenter's dashboard may; it always may."""
        with self._lock:
            if self._closed:
                return "the console is shutting down"
            if self._paused_since is not None:
                return PAUSED
            return self._proceed(by)

    def _proceed(self, by: str) -> str | None:
        if self._phase != "gate":
            return f"nothing waits for Continue now ({self._public_message()})"
        if by != "experimenter" and self.procedure.gate == "experimenter":
            return "the experimenter starts the next episode: please wait"
        self._phase, self._message = "running", "the next episode begins"
        self._gates.put(True)
        self._changed()
        return None

    # ------------------------------------------------------------------ the experimenter

    def pause(self) -> str | None:
        """Pause the participant: every answer is refused until :meth:`resume` (the open
        prompt stays open; the time paused is not part of its decision time)."""
        with self._lock:
            if self._closed:
                return "the console is shutting down"
            if self._paused_since is not None:
                return "the study is paused already"
            if self._phase in ("done", "error", "closed"):
                return f"nothing to pause: {self._message}"
            self._paused_since = time.monotonic()
            self._changed()
            return None

    def resume(self) -> str | None:
        """End a pause."""
        with self._lock:
            if self._paused_since is None:
                return "the study is not paused"
            self._paused_total += time.monotonic() - self._paused_since
            self._paused_since = None
            self._changed()
            return None

    def paused_s(self) -> float:
        """Seconds the console has been paused so far (monotonic, cumulative)."""
        with self._lock:
            since = self._paused_since
            return self._paused_total + (0.0 if since is None else time.monotonic() - since)

    def replay_episode(self) -> str | None:
        """Discard the episode under way and play it again from its first step (at its next
        prompt, or now if one is open)."""
        return self._interrupt_episode("replay")

    def end_episode_now(self) -> str | None:
        """End the episode under way after its last executed step; it is kept, marked ended
        by the experimenter, and the study goes on as after the step limit."""
        return self._interrupt_episode("end")

    def _interrupt_episode(self, kind: str) -> str | None:
        with self._lock:
            if self._closed:
                return "the console is shutting down"
            if not self._in_episode:
                return f"no episode is under way ({self._message})"
            if self._interrupt is not None:
                return f"the episode is being stopped already ({self._interrupt})"
            self._interrupt = kind
            self._prompt = None  # the open prompt is closed: an answer racing this is refused
            self._phase = "running"
            if kind == "replay" and self._lh_step is not None:
                self._restarted.add(self._lh_step)
            self._message = (
                "the experimenter restarts the episode"
                if kind == "replay"
                else "the experimenter ended the episode"
            )
            self._answers.put(_INTERRUPT)
            self._changed()
            return None

    def submit_questionnaire(
        self,
        run_id: int,
        scores: list[int],
        tlx: list[int] | None = None,
        comment: str | None = None,
    ) -> str | None:
        """Answer the open questionnaire (the Table-3 scores in item order; the NASA-TLX in
        subscale order and the comment where the study asks them); return the reason if
        refused."""
        with self._lock:
            if self._closed:
                return "the console is shutting down"
            if self._questionnaire is None:
                return "no questionnaire is open"
            if self._paused_since is not None:
                return PAUSED
            if run_id != self._questionnaire.run_id:
                return (
                    f"run {run_id} is not the run whose questionnaire is open "
                    f"(run {self._questionnaire.run_id})"
                )
            low, high = SCALE
            if len(scores) != len(ITEMS) or not all(low <= s <= high for s in scores):
                return f"answer each of the {len(ITEMS)} items with a score {low}..{high}"
            answers = self._extras(tlx, comment)
            if isinstance(answers, str):
                return answers
            self._questionnaire = None
            self._phase = "running"
            self._message = "answers saved"
            items = dict(zip(sorted(ITEMS), scores, strict=True))
            self._scores.put(Answers(items, *answers))
            self._changed()
            return None

    def _extras(
        self, tlx: list[int] | None, comment: str | None
    ) -> tuple[dict[str, int] | None, str | None] | str:
        """The NASA-TLX and comment as the study asks them, or the reason they are refused."""
        procedure, ratings = self.procedure, None
        if procedure.tlx:
            if tlx is None or len(tlx) != len(TLX_SCALES):
                return (
                    f"rate each of the {len(TLX_SCALES)} workload scales ({', '.join(TLX_SCALES)})"
                )
            ratings = dict(zip(TLX_SCALES, tlx, strict=True))
            reason = check_tlx(ratings)
            if reason is not None:
                return reason
        elif tlx is not None:
            return "this study does not ask the workload scales: send the Table-3 scores only"
        if procedure.comment:
            text = comment or ""
            reason = check_comment(text)
            return reason if reason is not None else (ratings, text)
        if comment:
            return "this study does not ask for a comment: send the scores only"
        return (ratings, None)

    # ------------------------------------------------------------------ from the runner

    def begin_run(self, run: RunInfo) -> None:
        """A new experiment of the participant starts (or resumes)."""
        with self._lock:
            self._run = run
            self._experiment = get_experiment(run.protocol or run.experiment)
            self._phase = "running"
            self._message = (
                "The practice begins" if run.protocol is not None else f"Part {run.part} begins"
            )
            self._changed()

    def ask_questionnaire(self, spec: Any) -> Answers:
        """Show the Table-3 items (and the NASA-TLX and comment box where the study asks them)
        for the run of ``spec`` and wait for the answers.

        ``spec`` is the :class:`~shared_autonomy.study.runner.RunSpec`; this is the
        ``questionnaire`` callback of :func:`~shared_autonomy.study.runner.execute_run`.
        """
        with self._lock:
            if self._closed:
                raise ConsoleClosed("the console was shut down")
            run = self._run
            if run is None or run.run_id != spec.run_id:
                run = RunInfo(spec.run_id, spec.experiment, 0, 1, spec.config.episodes, False)
            self._questionnaire = run
            self._prompt = None
            self._phase = "questionnaire"
            self._message = "This part is complete: please answer a few questions about it"
            self._changed()
        while True:
            try:
                scores = self._scores.get(timeout=self.poll_s)
            except queue.Empty:
                continue
            if scores is None:
                raise ConsoleClosed("the console was shut down while the questionnaire was open")
            return scores

    def expect_resume(self) -> None:
        """The console was started for a participant who has episodes already: with a gate
        (``[procedure] gate``), the first episode it begins waits for Continue, as between
        two episodes, since the scene is not known to be reset."""
        with self._lock:
            self._resuming = True

    def expect_replay(self, lh_steps: Iterable[int]) -> None:
        """The next run replays these half-written episodes: the page will say so when each
        begins again (``notice``), until it ends."""
        with self._lock:
            self._replays = {int(k) for k in lh_steps}

    def set_phase(self, phase: str, message: str) -> None:
        """Set the console's phase (one of :data:`PHASES`) and its message."""
        if phase not in PHASES:
            raise ValueError(f"phase {phase!r} is not one of {PHASES}")
        with self._lock:
            self._phase, self._message = phase, message
            self._changed()

    def set_report(self, url: str | None) -> None:
        """Where the page links the analysis report (a path under the console's origin)."""
        with self._lock:
            self._report = url
            self._changed()

    def close(self) -> None:
        """Shut down: a waiting ``respond`` or questionnaire raises :class:`ConsoleClosed`."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._prompt = None
            self._phase, self._message = "closed", "the console was shut down"
            self._answers.put(None)
            self._scores.put(None)
            self._gates.put(None)
            self._changed()

    @property
    def closed(self) -> bool:
        return self._closed

    # ------------------------------------------------------------------ state

    def snapshot(self) -> Snapshot:
        """The console's state as plain JSON values (what ``GET /api/state`` returns)."""
        with self._lock:
            return self._snapshot()

    def _public_message(self) -> str:
        """The message as the participant may read it (:func:`.page_state.public_message`)."""
        return public_message(self._phase, self._message)

    def _snapshot(self) -> Snapshot:
        prompt, experiment, run = self._prompt, self._experiment, self._run
        paused = self._paused_since is not None
        buttons = button_states(prompt, experiment, self._public_message())
        if self._phase == "gate":
            by_experimenter = self.procedure.gate == "experimenter"
            buttons["Continue"] = ButtonState(
                not by_experimenter,
                "the experimenter starts the next episode" if by_experimenter else "",
            )
        if paused:
            buttons = {name: ButtonState(False, PAUSED) for name in buttons}
        return {
            "version": self._version,
            "boot": self._boot,
            "phase": self._phase,
            "message": self._message,
            "notice": self._notice,
            "participant": self.participant,
            "experiment": None if experiment is None else experiment.name,
            "experiment_info": experiment_state(experiment),
            "progress": None if run is None else asdict(run),
            "lh_step": self._lh_step,
            "world": self._world,
            "proposal": proposal_state(prompt),
            "prompt": None if prompt is None else prompt_state(prompt, self._prompt_id),
            "buttons": {name: state.as_dict() for name, state in buttons.items()},
            "counters": asdict(self._counters),
            "last_answer": self._last,
            "questionnaire": questionnaire_state(self._questionnaire, self.procedure),
            "report": self._report,
            "layout": layout_state(self.layout),
            "paused": paused,
            "in_episode": self._in_episode,
            "stopping": self._interrupt,
            "procedure": {"gate": self.procedure.gate, "bars": self.procedure.bars},
        }
