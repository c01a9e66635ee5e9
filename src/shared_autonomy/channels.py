"""Interaction channels (Blocks III and IV): typed human signals and what each experiment allows.

The controller of the paper's Figure 5c has three human-to-autonomy channels:

- ``ch1`` direct action buttons ``b3 ∈ {0, 1, 2, 3}`` (L, R, F, B);
- ``ch2`` the override button ``b1``;
- ``ch3`` the rating buttons ``b2 = {b20, b21}`` (negative, positive; the paper's
  satisfaction buttons), passive: one press is a step's ``rating``.

The autonomy-to-human channel is the :class:`Prompt`: the proposed action, the probabilities
behind it and the world as the operator sees it.

:class:`ExperimentConfig` is one row of the paper's Table 2; :data:`EXPERIMENTS` holds the five.
A signal the experiment does not allow at that moment is refused by :func:`check_signals`
with a reason, before anything changes.

>>> exp = EXPERIMENTS["EXP-4"]
>>> exp.live_terms, exp.direct_after_override, exp.direct_after_unload, exp.shft
((True, True, True, True), True, True, False)
>>> rate_or_override = Allowed(rating=True, override=True)
>>> check_signals(Signals(rating=+1, override=True), rate_or_override) is None
True
>>> check_signals(Signals(direct_action=2), rate_or_override)[:37]
'a direct action is not allowed now: d'
>>> from_buttons(good=True, bad=True).reason
'both rating buttons were pressed: press Good or Bad, not both'
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from enum import StrEnum

import numpy as np
from numpy.typing import NDArray

from shared_autonomy.env.actions import N_ACTIONS, Action
from shared_autonomy.env.layout import Cell
from shared_autonomy.errors import ConfigError, SharedAutonomyError


class SignalRefused(SharedAutonomyError):
    """A human signal the protocol does not allow at this moment; nothing was changed."""


@dataclass(frozen=True)
class Signals:
    """What the operator sent at one prompt: any of the three channels, or nothing."""

    override: bool = False
    """``b1``: reject the proposed action (the robot returns to ``s``)."""
    rating: int = 0
    """``b2``: +1 (positive), −1 (negative) or 0 (no rating)."""
    direct_action: int | None = None
    """``b3``: the human's own action code 0..3, or ``None``."""

    @property
    def empty(self) -> bool:
        return not self.override and self.rating == 0 and self.direct_action is None


@dataclass(frozen=True)
class ButtonReading:
    """Block III, the human encoder: raw presses turned into :class:`Signals`, or a refusal."""

    signals: Signals | None
    reason: str | None = None


def from_buttons(
    override: bool = False, good: bool = False, bad: bool = False, direct: int | None = None
) -> ButtonReading:
    """Encode one reading of the controller's buttons.

    Both rating buttons at once, or a direct-action index outside 0..3, is refused.
    """
    if good and bad:
        return ButtonReading(None, "both rating buttons were pressed: press Good or Bad, not both")
    if direct is not None and not _action_code(direct):
        return ButtonReading(
            None, f"direct action {direct!r} is not an action code 0..3 (L=0, R=1, F=2, B=3)"
        )
    rating = 1 if good else (-1 if bad else 0)
    return ButtonReading(Signals(override, rating, None if direct is None else int(direct)))


class Moment(StrEnum):
    """When the protocol asks the operator (Algorithm 2 inside Algorithm 1's loop)."""

    PLAN_START = "plan_start"
    """Before the autonomy proposes, at the start of a plan (the episode's first step and the
    step after each unload): a direct action here opens a short-horizon step."""
    PROPOSAL = "proposal"
    """The autonomy's action is shown: rate it and/or override it."""
    AFTER_OVERRIDE = "after_override"
    """Right after an override: give a direct action, or none for the next-best action."""


@dataclass(frozen=True)
class Allowed:
    """Which channels are open at a prompt."""

    rating: bool = False
    override: bool = False
    direct: bool = False
    hint: str = ""
    """Why a closed channel is closed (shown by the console)."""


@dataclass(frozen=True)
class WorldView:
    """The world as the operator sees it at a prompt."""

    cell: Cell
    carried: int
    capacity: int
    standing: tuple[Cell, ...]
    """Object cells still standing (layout order)."""
    storage: Cell
    goal_space: tuple[Cell, ...]
    mask: tuple[bool, ...]
    """Permissible actions at ``cell``."""


@dataclass(frozen=True)
class Prompt:
    """The autonomy-to-human channel: what the operator is shown and asked at one moment."""

    moment: Moment
    allowed: Allowed
    world: WorldView
    experiment: str
    lh_step: int
    """The episode's long-horizon step (0 the warm-up; one episode per LH step)."""
    step: int
    proposal: int | None = None
    """The action the autonomy proposes (PROPOSAL) or just had overridden (AFTER_OVERRIDE)."""
    proposed_by: str = ""
    """``autonomy``, ``shft`` or ``next_best``."""
    probs: NDArray[np.float64] | None = None
    """Probabilities behind the proposal (the posterior when SHFT is active)."""
    prior: NDArray[np.float64] | None = None
    """π0 at this state (equal to ``probs`` unless SHFT is active)."""
    goal: Cell | None = None
    """The inferred goal g* of the open short-horizon step, if any."""
    overridden: tuple[int, ...] = field(default=())
    """Actions already overridden at this state."""
    plan: tuple[Cell, ...] = field(default=())
    """At a proposal, for an operator that shows it: the cells the robot would move through
    from here if nobody stepped in, the proposal's first (:mod:`~shared_autonomy.session.plan`);
    empty otherwise."""


def overridden_reason(action: int) -> str:
    """Why an overridden action cannot come back as the person's direct action: it would be
    recorded both as rejected and as the expert's choice."""
    name = ("Left", "Right", "Forward", "Back")[action]
    return (
        f"{name} was just overridden here: give another direction, or Continue for the "
        "robot's next best action"
    )


def _action_code(value: object) -> bool:
    """``value`` is an action code: an integer 0..3 (not a bool, nor a float cut to one)."""
    return (
        isinstance(value, int | np.integer)
        and not isinstance(value, bool)
        and 0 <= int(value) < N_ACTIONS
    )


def check_signals(signals: Signals, allowed: Allowed) -> str | None:
    """The reason ``signals`` are refused at a prompt that allows ``allowed``, or ``None``."""
    rating = signals.rating
    if (
        isinstance(rating, bool)
        or not isinstance(rating, int | np.integer)
        or rating not in (-1, 0, 1)
    ):
        return f"rating {rating!r} must be the integer -1, 0 or +1"
    if signals.direct_action is not None:
        code = signals.direct_action
        if not _action_code(code):
            return f"direct action {code!r} is outside 0..3 (L=0, R=1, F=2, B=3)"
        if not allowed.direct:
            return "a direct action is not allowed now: " + (
                allowed.hint
                or "direct actions are allowed only right after an override or at the start "
                "of a plan, where the experiment opens those windows"
            )
    if signals.override and not allowed.override:
        return "an override is not allowed now: " + (
            allowed.hint or "only a proposed action can be overridden"
        )
    if signals.rating and not allowed.rating:
        return "a rating is not allowed now: only an autonomous action can be rated"
    return None


def require(
    signals: Signals,
    allowed: Allowed,
    world: WorldView | None = None,
    overridden: tuple[int, ...] = (),
) -> Signals:
    """Return ``signals`` if allowed (and a direct action is permissible and not one the
    person has just overridden at this state), else raise :class:`SignalRefused`."""
    reason = check_signals(signals, allowed)
    direct = signals.direct_action
    if reason is None and world is not None and direct is not None and not world.mask[direct]:
        reason = (
            f"direct action {Action(direct).name} is impermissible at cell {list(world.cell)}: "
            "it leaves the band"
        )
    if reason is None and direct is not None and int(direct) in overridden:
        reason = overridden_reason(int(direct))
    if reason is not None:
        raise SignalRefused(reason)
    return signals


# --------------------------------------------------------------------------- experiments


@dataclass(frozen=True)
class ExperimentConfig:
    """One experiment of the user study (a row of the paper's Table 2)."""

    name: str
    r1: bool = True
    """Task reward R1 live."""
    r2: bool = False
    """Deviation of the autonomous action from the human's direct action, R2, live."""
    r3: bool = False
    """The rating R3 live (ratings are *collected* in every experiment, §6.3)."""
    r4: bool = True
    """Override penalty R4 live."""
    direct_after_override: bool = False
    """A direct action is allowed right after an override ("R4 w/ aH")."""
    direct_after_unload: bool = False
    """A direct action is allowed at the start of each plan ("aH input")."""
    shft: bool = False
    """Short-horizon fine-tuning: Bayesian goal inference and the aligned posterior."""
    lhft: bool = True
    """Long-horizon fine-tuning: a shared-PPO update after each episode."""
    weights: tuple[float, float, float, float] = (1.0, 4.0, 8.0, 16.0)
    """``c`` of Eq. 4, the paper's §7.2 values."""
    description: str = ""
    arbitration: str | None = None
    """How the proposal is made (:mod:`shared_autonomy.arbitration`); ``None``: the paper's —
    ``adapting`` (SHFT) where ``shft`` is on, else ``none`` (π0 alone)."""

    def __post_init__(self) -> None:
        if len(self.weights) != 4 or not all(np.isfinite(w) and w >= 0 for w in self.weights):
            raise ConfigError(
                f"experiment {self.name!r}: field 'weights' = {self.weights!r} must be 4 finite "
                "numbers c1..c4 >= 0 (each term has its sign: R4 = −1 lowers the reward by c4)"
            )

    @property
    def live_terms(self) -> tuple[bool, bool, bool, bool]:
        return (self.r1, self.r2, self.r3, self.r4)

    @property
    def method(self) -> str:
        """The arbitration this experiment proposes by."""
        if self.arbitration is not None:
            return self.arbitration
        return "adapting" if self.shft else "none"


EXPERIMENTS: dict[str, ExperimentConfig] = {
    "EXP-1": ExperimentConfig(
        "EXP-1",
        description="Override only; the autonomy falls back to its next best action.",
    ),
    "EXP-2": ExperimentConfig(
        "EXP-2", r3=True, description="EXP-1 plus satisfaction feedback in the reward (R3)."
    ),
    "EXP-3": ExperimentConfig(
        "EXP-3",
        r2=True,
        r3=True,
        direct_after_override=True,
        description="EXP-2 plus a direct action right after an override (R2).",
    ),
    "EXP-4": ExperimentConfig(
        "EXP-4",
        r2=True,
        r3=True,
        direct_after_override=True,
        direct_after_unload=True,
        description="EXP-3 plus a direct action at the start of each plan, without SHFT.",
    ),
    "EXP-5": ExperimentConfig(
        "EXP-5",
        r2=True,
        r3=True,
        direct_after_override=True,
        direct_after_unload=True,
        shft=True,
        description="EXP-4 with short-horizon fine-tuning (Bayesian goal inference).",
    ),
}


def get_experiment(name: str | int) -> ExperimentConfig:
    """An experiment by name (``EXP-3``, ``exp3``, ``3``), or a variant of one that differs only
    in its arbitration: ``EXP-5:blend`` (see :data:`shared_autonomy.arbitration.ARBITRATIONS`).

    >>> get_experiment("5:hindsight").name, get_experiment("EXP-5:hindsight").method
    ('EXP-5:hindsight', 'hindsight')
    """
    base, _, method = str(name).strip().partition(":")
    text = base.strip().upper().replace("EXP-", "").replace("EXP", "")
    key = f"EXP-{text}"
    if key not in EXPERIMENTS:
        raise ConfigError(
            f"experiment {name!r} is unknown; choose one of: {', '.join(EXPERIMENTS)} "
            "(optionally with an arbitration, e.g. EXP-5:blend)"
        )
    if not method:
        return EXPERIMENTS[key]
    from shared_autonomy.arbitration.registry import ARBITRATIONS

    method = method.strip().lower()
    if method not in ARBITRATIONS:
        raise ConfigError(
            f"experiment {name!r}: arbitration {method!r} is unknown; choose one of: "
            + ", ".join(ARBITRATIONS)
        )
    experiment = EXPERIMENTS[key]
    return replace(
        experiment,
        name=f"{key}:{method}",
        arbitration=method,
        description=f"{experiment.description} Arbitration: {method}.",
    )
