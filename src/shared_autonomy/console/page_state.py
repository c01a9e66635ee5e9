"""What the page is shown: the participant's progress records and the snapshot's JSON parts.

:class:`~shared_autonomy.console.WebOperator` keeps the console's state; the functions here
turn its parts (the layout, the world, the open prompt, the experiment, the questionnaire)
into the plain JSON values of :meth:`~shared_autonomy.console.WebOperator.snapshot`, and
word the page's instruction and the last answer.

>>> from shared_autonomy.env import load_layout
>>> world = initial_world(load_layout("lab"))
>>> world["cell"], world["carried"], world["remaining"]
([0, 0], 0, [[2, 2], [1, -3]])
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from shared_autonomy.channels import ExperimentConfig, Moment, Prompt, Signals
from shared_autonomy.env.layout import Cell, Layout
from shared_autonomy.study.procedure import ProcedureConfig
from shared_autonomy.study.questionnaire import ITEMS, SCALE
from shared_autonomy.study.workload import MAX_COMMENT, TLX_RANGE, TLX_SCALES, TLX_STEP

from .protocol import action_name, direct_windows

Snapshot = dict[str, Any]
"""The console's state as plain JSON values (``GET /api/state``, the socket's ``state``)."""


@dataclass
class Counters:
    """The episode's counts so far, as the database's episode row will hold them."""

    n_steps: int = 0
    """Protocol records: each answered proposal, plus each direct action after an override."""
    n_overrides: int = 0
    n_positive: int = 0
    n_negative: int = 0
    n_direct: int = 0
    n_shown: int = 0
    """Autonomous actions shown (answered proposals): the denominator of the §6.3 rates."""

    @staticmethod
    def ends_step(prompt: Prompt, signals: Signals) -> bool:
        """Whether ``signals`` complete the protocol step ``prompt`` belongs to (its records
        are then kept even if the experimenter ends the episode next): a proposal let run, or
        the human's own action after an override."""
        if prompt.moment is Moment.PROPOSAL:
            return not signals.override
        return prompt.moment is Moment.AFTER_OVERRIDE and signals.direct_action is not None

    def count(self, prompt: Prompt, signals: Signals) -> None:
        """Add the accepted answer ``signals`` to ``prompt``."""
        if prompt.moment is Moment.PROPOSAL:
            self.n_steps += 1
            self.n_shown += 1
            self.n_overrides += int(signals.override)
            self.n_positive += int(signals.rating > 0)
            self.n_negative += int(signals.rating < 0)
        elif signals.direct_action is not None:
            self.n_direct += 1
            if prompt.moment is Moment.AFTER_OVERRIDE:
                self.n_steps += 1  # the human's action is a record of its own


@dataclass(frozen=True)
class RunInfo:
    """Where the participant is in their study."""

    run_id: int
    experiment: str
    index: int
    """Position of the experiment in the participant's order (0-based)."""
    total: int
    """Experiments the participant runs."""
    episodes: int
    """``N_s``, episodes of this experiment."""
    learning: bool
    """A long-horizon update follows each episode."""
    protocol: str | None = None
    """The experiment whose channels the run uses, where ``experiment`` names a practice
    block."""
    part: int = 0
    """The participant's name for the run: part ``part`` of ``parts`` (1-based; 0 for the
    practice block), numbered without naming the experiment."""
    parts: int = 0


def cell(value: Cell) -> list[int]:
    return [int(value[0]), int(value[1])]


def _floats(values: Any) -> list[float] | None:
    return None if values is None else [float(v) for v in np.asarray(values, dtype=float)]


def layout_state(layout: Layout) -> dict[str, Any]:
    """The world's fixed drawing: rings, sectors, objects, storage, start, limits."""
    geometry = layout.geometry
    return {
        "name": layout.name,
        "rings": layout.rings,
        "sectors": list(layout.sectors),
        "inner_radius": geometry.inner_radius,
        "ring_width": geometry.ring_width,
        "sector_width_deg": geometry.sector_width_deg,
        "objects": [cell(c) for c in layout.objects],
        "storage": cell(layout.storage),
        "start": cell(layout.start),
        "capacity": layout.capacity,
        "max_steps": layout.max_steps,
    }


def initial_world(layout: Layout) -> dict[str, Any]:
    """The world before the first prompt of an episode (no mask known yet)."""
    return {
        "cell": cell(layout.start),
        "carried": 0,
        "capacity": layout.capacity,
        "remaining": [cell(c) for c in layout.objects],
        "storage": cell(layout.storage),
        "mask": None,
    }


def prompt_world(prompt: Prompt) -> dict[str, Any]:
    """The world as ``prompt`` shows it."""
    world = prompt.world
    return {
        "cell": cell(world.cell),
        "carried": world.carried,
        "capacity": world.capacity,
        "remaining": [cell(c) for c in world.standing],
        "storage": cell(world.storage),
        "mask": list(world.mask),
    }


def prompt_state(prompt: Prompt, prompt_id: int) -> dict[str, Any]:
    """The open prompt: its moment, proposal, the prior and posterior bars, what it allows."""
    probs, prior = _floats(prompt.probs), _floats(prompt.prior)
    shft = prompt.proposed_by == "shft" or (
        probs is not None and prior is not None and not np.allclose(probs, prior)
    )
    return {
        "id": prompt_id,
        "moment": prompt.moment.value,
        "step": prompt.step,
        "proposal": None if prompt.proposal is None else int(prompt.proposal),
        "proposal_name": action_name(prompt.proposal),
        "proposed_by": prompt.proposed_by,
        "probs": probs,
        "prior": prior,
        "shft": bool(shft),
        "goal": None if prompt.goal is None else cell(prompt.goal),
        "overridden": [int(a) for a in prompt.overridden],
        "plan": [cell(c) for c in prompt.plan],
        "allowed": {
            "rating": prompt.allowed.rating,
            "override": prompt.allowed.override,
            "direct": prompt.allowed.direct,
            "hint": prompt.allowed.hint,
        },
    }


def proposal_state(prompt: Prompt | None) -> dict[str, Any] | None:
    """The action proposed at an open proposal prompt (``None`` at any other moment)."""
    if prompt is None or prompt.moment is not Moment.PROPOSAL or prompt.proposal is None:
        return None
    return {
        "action": int(prompt.proposal),
        "name": action_name(prompt.proposal),
        "proposed_by": prompt.proposed_by,
    }


def experiment_state(experiment: ExperimentConfig | None) -> dict[str, Any] | None:
    """The running experiment's channels (Table 2)."""
    if experiment is None:
        return None
    return {
        "name": experiment.name,
        "description": experiment.description,
        "shft": experiment.shft,
        "lhft": experiment.lhft,
        "direct_after_override": experiment.direct_after_override,
        "direct_after_unload": experiment.direct_after_unload,
        "direct_windows": direct_windows(experiment),
    }


def questionnaire_state(
    run: RunInfo | None, procedure: ProcedureConfig | None = None
) -> dict[str, Any] | None:
    """The open questionnaire (``None`` when none is open): the Table-3 items and, where the
    study's procedure asks them, the NASA-TLX subscales and a comment box."""
    if run is None:
        return None
    procedure = procedure or ProcedureConfig()
    tlx = [
        {"scale": name, "text": text, "low": low, "high": high}
        for name, (text, low, high) in TLX_SCALES.items()
    ]
    return {
        "run": run.run_id,
        "experiment": run.experiment,
        "items": [{"item": k, "text": text} for k, text in ITEMS.items()],
        "scale": list(SCALE),
        "tlx": tlx if procedure.tlx else None,
        "tlx_range": [*TLX_RANGE, TLX_STEP],
        "comment": procedure.comment,
        "comment_max": MAX_COMMENT,
    }


def instruction(prompt: Prompt) -> str:
    """What the page asks of the participant at ``prompt``."""
    if prompt.moment is Moment.PLAN_START:
        return (
            "A new plan starts: give a direction to tell the robot where you want to go "
            "(it plans its move with it), or Continue to let it choose"
        )
    if prompt.moment is Moment.AFTER_OVERRIDE:
        return (
            f"You overrode {action_name(prompt.proposal)}: give your own direction (the robot "
            "takes it), or Continue for the robot's next best action"
        )
    return (
        f"The robot proposes {action_name(prompt.proposal)}: Good or Bad rates it and lets it "
        "run; Override rejects it"
    )


def describe(prompt: Prompt, signals: Signals) -> str:
    """The answer ``signals`` in the buttons' words ("Override Left", "Bad", "Continue")."""
    if signals.override:  # its −1 goes with it: one press
        return f"Override {action_name(prompt.proposal)}"
    if signals.rating:
        return "Good" if signals.rating > 0 else "Bad"
    if signals.direct_action is not None:
        return action_name(signals.direct_action) or ""
    return "Continue"


BRIEFING = (
    "Your task: the robot collects the objects one at a time and brings each into the storage "
    "cell, in the order you choose. At each step it proposes a move: press Good if it is "
    "the move you want, Bad if it is not, and Override to stop a move and take it back. "
    "When the page allows it, give the direction you want with the arrows."
)
"""The task as the participant's page states it (no condition, no method)."""

_BLIND_MESSAGES = {
    "report": "Thank you! Your session is being saved…",
    "done": "Thank you: the study is complete.",
    "error": "The session has stopped: please call the experimenter.",
}
"""What the participant reads in the phases whose message is the experimenter's."""


def public_message(phase: str, message: str) -> str:
    """``message`` as the participant may read it: in the report, done and error phases the
    message is the experimenter's (a path, an error), replaced by a plain one. Button hints
    and refusal reasons quote this, never the experimenter's message.

    >>> public_message("error", "the study stopped: KeyError: 'EXP-4'")
    'The session has stopped: please call the experimenter.'
    """
    return _BLIND_MESSAGES.get(phase, message)


def blinded(snapshot: Snapshot) -> Snapshot:
    """The participant's view of the console's full ``snapshot``: the task, the world, the
    robot's proposal in plain words, the controller and the questionnaire, with no experiment
    name, no condition, no method words (π, SHFT, LH, rewards), no report; the probability
    bars (and the inferred goal) only where the study's ``[procedure] bars`` shows them.

    >>> from shared_autonomy.console import WebOperator
    >>> from shared_autonomy.env import load_layout
    >>> full = WebOperator(load_layout("lab"), participant="H01").snapshot()
    >>> sorted(set(full) - set(blinded(full)))
    ['experiment', 'experiment_info', 'in_episode', 'lh_step', 'procedure', 'report', 'stopping']
    """
    bars = bool(snapshot["procedure"]["bars"])
    run = snapshot["progress"]
    lh_step = snapshot["lh_step"]
    prompt = snapshot["prompt"]
    if prompt is not None:
        prompt = {k: v for k, v in prompt.items() if k not in ("proposed_by",)}
        if not bars:
            prompt = {**prompt, "probs": None, "prior": None, "shft": False, "goal": None}
    proposal = snapshot["proposal"]
    if proposal is not None:
        proposal = {"action": proposal["action"], "name": proposal["name"]}
    questionnaire = snapshot["questionnaire"]
    if questionnaire is not None:
        questionnaire = {k: v for k, v in questionnaire.items() if k != "experiment"}
    phase = snapshot["phase"]
    return {
        "version": snapshot["version"],
        "boot": snapshot["boot"],
        "phase": phase,
        "message": public_message(phase, snapshot["message"]),
        "notice": snapshot["notice"],
        "participant": snapshot["participant"],
        "briefing": BRIEFING,
        "progress": None
        if run is None
        else {
            "practice": run["protocol"] is not None,
            "part": run["part"],
            "parts": run["parts"],
            "episodes": run["episodes"],
        },
        "episode": None if lh_step is None else lh_step + 1,
        "world": snapshot["world"],
        "proposal": proposal,
        "prompt": prompt,
        "buttons": snapshot["buttons"],
        "counters": snapshot["counters"],
        "last_answer": snapshot["last_answer"],
        "questionnaire": questionnaire,
        "layout": snapshot["layout"],
        "paused": snapshot["paused"],
        "bars": bars,
    }
