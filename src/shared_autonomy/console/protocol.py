"""The console's socket messages (validated with pydantic) and the gating of its buttons.

Messages from the page are JSON objects with a ``type``; :func:`parse_message` turns raw
text into one of the models below or into a refusal reason that names the field, the value
and the fix. Nothing is ever acted on before it parses.

>>> parse_message('{"type": "signals", "prompt": 3, "rating": 1}')
SignalsMessage(type='signals', prompt=3, override=False, rating=1, direct_action=None)
>>> parse_message('{"type": "signals", "prompt": 3, "direct_action": 7}')
"field 'direct_action' = 7: must be at most 3 (direct actions are L=0, R=1, F=2, B=3)"
>>> parse_message('{"type": "dance"}').split(";")[0]
"unknown message type 'dance'"

:func:`button_states` says, for the open prompt of an experiment, which of the controller's
buttons are enabled and, for each disabled one, why (Table 2's windows).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, ValidationError

from shared_autonomy.channels import ExperimentConfig, Moment, Prompt, Signals, overridden_reason
from shared_autonomy.study.questionnaire import ITEMS, SCALE
from shared_autonomy.study.workload import MAX_COMMENT, TLX_RANGE, TLX_SCALES, TLX_STEP

#: Longest message the console reads, bytes; anything longer is refused unread (room for a
#: questionnaire with a 2,000-character comment).
MAX_MESSAGE_BYTES = 16384

#: Deepest nesting of arrays and objects a message may have (the page sends depth 2); deeper
#: ones are refused before parsing, so no JSON of any shape can exhaust the parser's recursion.
MAX_MESSAGE_DEPTH = 8

#: The controller's buttons, by accessible name; directions in action-code order L, R, F, B.
DIRECTIONS = ("Left", "Right", "Forward", "Back")
BUTTONS = ("Override", "Good", "Bad", *DIRECTIONS, "Continue")


class _Message(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)


class HelloMessage(_Message):
    """First message of every connection: which tab this is (kept across reloads)."""

    type: Literal["hello"]
    client: str = Field(pattern=r"^[A-Za-z0-9_-]{8,64}$")
    """A random id the tab keeps in ``sessionStorage``: a reload is the same tab."""


class SignalsMessage(_Message):
    """The answer to the open prompt: the channels of Algorithm 2 (empty = Continue)."""

    type: Literal["signals"]
    prompt: int = Field(ge=0)
    """Id of the prompt answered; an answer to any other prompt is refused."""
    override: bool = False
    rating: int = Field(default=0, ge=-1, le=1)
    """−1, 0 or +1, an integer (``true`` and ``1.0`` are refused, as for the other fields)."""
    direct_action: int | None = Field(default=None, ge=0, le=3)


class TakeControlMessage(_Message):
    """Ask for control when no tab holds it."""

    type: Literal["take_control"]


TlxRating = Annotated[int, Field(ge=TLX_RANGE[0], le=TLX_RANGE[1], multiple_of=TLX_STEP)]


class QuestionnaireMessage(_Message):
    """The five Table-3 items answered on the 7-point scale, in item order."""

    type: Literal["questionnaire"]
    run: int = Field(ge=0)
    scores: list[Annotated[int, Field(ge=SCALE[0], le=SCALE[1])]] = Field(
        min_length=len(ITEMS), max_length=len(ITEMS)
    )
    tlx: (
        list[Annotated[int, Field(ge=TLX_RANGE[0], le=TLX_RANGE[1], multiple_of=TLX_STEP)]] | None
    ) = Field(default=None, min_length=len(TLX_SCALES), max_length=len(TLX_SCALES))
    """The NASA-TLX subscales in order (mental, physical, temporal, performance, effort,
    frustration), when the study asks them."""
    comment: str | None = Field(default=None, max_length=MAX_COMMENT)
    """The free-text comment, when the study asks one."""


class ProceedMessage(_Message):
    """Continue at the gate between episodes (``[procedure] gate``)."""

    type: Literal["proceed"]


class ControlMessage(_Message):
    """The experimenter's dashboard: pause or resume the participant, replay the episode under
    way from its first step, or end it now (kept, as an episode the experimenter ended)."""

    type: Literal["pause", "resume", "replay", "end_episode"]


EXPERIMENTER_ONLY = ("pause", "resume", "replay", "end_episode")
"""Message types only the experimenter's dashboard may send."""


class PingMessage(_Message):
    """Keep-alive; answered with ``pong``."""

    type: Literal["ping"]


ClientMessage = (
    HelloMessage
    | SignalsMessage
    | TakeControlMessage
    | QuestionnaireMessage
    | ProceedMessage
    | PingMessage
    | ControlMessage
)
_TYPES = ("hello", "signals", "take_control", "questionnaire", "proceed", "ping",
          *EXPERIMENTER_ONLY)  # fmt: skip
_ADAPTER: TypeAdapter[ClientMessage] = TypeAdapter(
    Annotated[ClientMessage, Field(discriminator="type")]
)
_FIXES = {
    "direct_action": " (direct actions are L=0, R=1, F=2, B=3)",
    "rating": " (Bad = -1, none = 0, Good = +1)",
    "scores": f" (one score {SCALE[0]}..{SCALE[1]} for each of the {len(ITEMS)} items)",
    "tlx": f" (one rating {TLX_RANGE[0]}..{TLX_RANGE[1]} in steps of {TLX_STEP} for each of "
    f"{', '.join(TLX_SCALES)})",
    "comment": f" (at most {MAX_COMMENT} characters)",
}


def parse_message(raw: str | bytes) -> ClientMessage | str:
    """The message in ``raw``, or the reason it is refused."""
    # A text frame is measured in UTF-8 bytes, not characters (a CJK comment is 3 bytes each).
    size = len(raw) if isinstance(raw, bytes) else len(raw.encode("utf-8", "surrogatepass"))
    if size > MAX_MESSAGE_BYTES:
        return f"message of {size} bytes is longer than {MAX_MESSAGE_BYTES}: not read"
    if _depth(raw) > MAX_MESSAGE_DEPTH:
        return f"message nests arrays or objects deeper than {MAX_MESSAGE_DEPTH}: not read"
    try:
        data = json.loads(raw)
    except (ValueError, UnicodeDecodeError):
        return 'message is not JSON: send an object such as {"type": "ping"}'
    if not isinstance(data, dict):
        return f"message must be a JSON object with a 'type', not {type(data).__name__}"
    kind = data.get("type")
    if kind not in _TYPES:
        return f"unknown message type {kind!r}; expected one of: {', '.join(_TYPES)}"
    try:
        message = _ADAPTER.validate_python(data)
    except ValidationError as error:
        return _reason(error, data)
    if isinstance(message, SignalsMessage) and message.override and message.rating == 1:
        # The page's Override is one press rated -1 (or unrated where ratings are off).
        return (
            'an override rated +1 contradicts itself: an override says "not this" (the page '
            "sends it rated -1, or unrated); to keep the action, rate it Good instead"
        )
    return message


def _depth(raw: str | bytes) -> int:
    """The deepest bracket nesting of ``raw``, brackets inside strings not counted (an upper
    bound of the JSON's depth, found without parsing).

    >>> _depth('{"a": [[1]], "b": "[[[["}')
    3
    """
    text = raw.decode("utf-8", "replace") if isinstance(raw, bytes) else raw
    depth = deepest = 0
    in_string = escaped = False
    for char in text:
        if in_string:
            if escaped:
                escaped = False
            elif char == "\\":
                escaped = True
            elif char == '"':
                in_string = False
        elif char == '"':
            in_string = True
        elif char in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif char in "]}":
            depth -= 1
    return deepest


def _reason(error: ValidationError, data: dict[str, Any]) -> str:
    first = error.errors()[0]
    location = [str(p) for p in first["loc"][1:]]  # loc[0] is the union tag
    field = location[0] if location else "?"
    if first["type"] == "extra_forbidden":
        return f"field {field!r} is not part of a {data['type']!r} message: remove it"
    if first["type"] == "missing":
        return f"field {field!r} is missing from the {data['type']!r} message"
    value = data.get(field)
    message = str(first["msg"]).replace("Input should be", "must be")
    message = message.replace("less than or equal to", "at most").replace(
        "greater than or equal to", "at least"
    )
    if field == "rating" and len(location) == 1:  # out of range, a bool or a float alike
        message = "must be the integer -1, 0 or 1"
    return f"field {field!r} = {json.dumps(value)}: {message}{_FIXES.get(field, '')}"


# --------------------------------------------------------------------------- button gating


@dataclass(frozen=True)
class ButtonState:
    """Whether a button can be pressed now, and if not, why."""

    enabled: bool
    hint: str = ""

    def as_dict(self) -> dict[str, Any]:
        return {"enabled": self.enabled, "hint": self.hint}


def direct_windows(experiment: ExperimentConfig) -> str:
    """Where ``experiment`` opens the direct-action channel, in words (Table 2)."""
    if experiment.direct_after_unload:
        return "right after an override, and at the start of each plan (after each unload)"
    if experiment.direct_after_override:
        return "only right after an override"
    return "none in this experiment"


def direct_hint(experiment: ExperimentConfig) -> str:
    """Why the direction buttons are off at a proposal of ``experiment``.

    The words never name the experiment: the participant's page shows them.

    >>> from shared_autonomy.channels import EXPERIMENTS
    >>> direct_hint(EXPERIMENTS["EXP-1"])
    "no direct actions in this part: rate the robot's action, or override it"
    >>> direct_hint(EXPERIMENTS["EXP-3"])
    'direct actions come only right after an override'
    """
    if not (experiment.direct_after_override or experiment.direct_after_unload):
        return "no direct actions in this part: rate the robot's action, or override it"
    return f"direct actions come {direct_windows(experiment)}"


def button_states(
    prompt: Prompt | None, experiment: ExperimentConfig | None, idle: str
) -> dict[str, ButtonState]:
    """Every button's state at ``prompt`` (``None``: nothing is asked; ``idle`` says why).

    >>> from shared_autonomy.channels import EXPERIMENTS, Allowed, WorldView
    >>> world = WorldView((0, 0), 0, 1, ((2, 2),), (0, 3), ((2, 2),), (True, True, True, False))
    >>> start = Prompt(Moment.PLAN_START, Allowed(direct=True), world, "EXP-5", 0, 0)
    >>> states = button_states(start, EXPERIMENTS["EXP-5"], "")
    >>> [name for name, state in states.items() if state.enabled]
    ['Left', 'Right', 'Forward', 'Continue']
    >>> states["Back"].hint
    'Back would leave the band at ring 0, sector 0'
    """
    if prompt is None or experiment is None:
        return {name: ButtonState(False, idle) for name in BUTTONS}
    allowed, world = prompt.allowed, prompt.world
    states: dict[str, ButtonState] = {}
    if prompt.moment is Moment.PROPOSAL:
        states["Override"] = ButtonState(
            allowed.override, "" if allowed.override else allowed.hint or "cannot override now"
        )
        states["Good"] = states["Bad"] = ButtonState(True)
        closed = direct_hint(experiment)
        for name in DIRECTIONS:
            states[name] = ButtonState(False, closed)
        states["Continue"] = ButtonState(True)
        return states
    nothing = (
        "nothing to override: the robot has not proposed an action yet"
        if prompt.moment is Moment.PLAN_START
        else "already overridden: give your own direction, or Continue for the robot's next best"
    )
    rate = "rate the robot's action once it proposes one"
    states["Override"] = ButtonState(False, nothing)
    states["Good"] = states["Bad"] = ButtonState(False, rate)
    for code, name in enumerate(DIRECTIONS):
        if not allowed.direct:
            states[name] = ButtonState(False, allowed.hint or "no direct action now")
        elif not world.mask[code]:
            states[name] = ButtonState(
                False,
                f"{name} would leave the band at ring {world.cell[0]}, sector {world.cell[1]}",
            )
        elif code in prompt.overridden:
            states[name] = ButtonState(False, overridden_reason(code))
        else:
            states[name] = ButtonState(True)
    states["Continue"] = ButtonState(True)
    return {name: states[name] for name in BUTTONS}


def action_name(code: int | None) -> str | None:
    """``Left``/``Right``/``Forward``/``Back`` for an action code (``None`` stays ``None``).

    >>> action_name(2), action_name(None)
    ('Forward', None)
    """
    return None if code is None else DIRECTIONS[int(code)]


def compose(name: str, moment: Moment, rated: bool = True) -> Signals:
    """The answer one press of the enabled button ``name`` sends at a prompt of ``moment``,
    as the page composes it. At a proposal, Good rates it +1 and Bad −1, and it runs (one
    press each); Override rejects it, rated −1 where the prompt takes a rating (``rated``: an
    override says "not this", as the simulated participant's does); Continue lets it run
    unrated. A direction is the person's direct action; Continue elsewhere gives none.

    >>> compose("Bad", Moment.PROPOSAL)
    Signals(override=False, rating=-1, direct_action=None)
    >>> compose("Override", Moment.PROPOSAL)
    Signals(override=True, rating=-1, direct_action=None)
    >>> compose("Forward", Moment.AFTER_OVERRIDE)
    Signals(override=False, rating=0, direct_action=2)
    """
    rating = -1 if rated and moment is Moment.PROPOSAL else 0
    if name == "Good":
        return Signals(rating=1)
    if name == "Bad":
        return Signals(rating=-1)
    if name == "Override":
        return Signals(override=True, rating=rating)
    if name == "Continue":
        return Signals()
    if name in DIRECTIONS:
        return Signals(direct_action=DIRECTIONS.index(name))
    raise ValueError(f"no button {name!r} (buttons: {', '.join(BUTTONS)})")
