"""After each experiment, besides Table 3: the raw NASA-TLX and a free-text comment (optional).

NASA-TLX (Hart & Staveland 1988) rates six subscales of workload from 0 (very low) to 100
(very high) in steps of 5 — for *performance* 0 is "perfect" and 100 "failure". The raw
score ("raw TLX", Hart 2006) is their unweighted mean, without the pairwise weighting. A
study asks them when its ``[procedure]`` says ``tlx = true`` and a comment when ``comment =
true``; only real participants answer them (a simulated one has no workload to report).

>>> answers = Answers({1: 5, 2: 6, 3: 5, 4: 4, 5: 6},
...                   tlx={"mental": 60, "physical": 10, "temporal": 40, "performance": 30,
...                        "effort": 50, "frustration": 20}, comment="The robot hesitated.")
>>> raw_tlx(answers.tlx)
35.0
>>> check_tlx({"mental": 62}).split(":")[0]
'workload scale mental = 62'
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

#: The six subscales, each with the question the participant is asked and its two ends.
TLX_SCALES: dict[str, tuple[str, str, str]] = {
    "mental": ("Mental demand: how mentally demanding was the task?", "Very low", "Very high"),
    "physical": (
        "Physical demand: how physically demanding was the task?",
        "Very low",
        "Very high",
    ),
    "temporal": (
        "Temporal demand: how hurried or rushed was the pace of the task?",
        "Very low",
        "Very high",
    ),
    "performance": (
        "Performance: how successful were you in accomplishing what you were asked to do?",
        "Perfect",
        "Failure",
    ),
    "effort": (
        "Effort: how hard did you have to work to accomplish your level of performance?",
        "Very low",
        "Very high",
    ),
    "frustration": (
        "Frustration: how insecure, discouraged, irritated, stressed and annoyed were you?",
        "Very low",
        "Very high",
    ),
}

TLX_RANGE = (0, 100)
TLX_STEP = 5
MAX_COMMENT = 2000
"""Longest comment kept, characters."""


@dataclass(frozen=True)
class Answers:
    """A real participant's answers after one experiment."""

    scores: Mapping[int, int]
    """Table 3, item → 1..7."""
    tlx: Mapping[str, int] | None = None
    """NASA-TLX subscale → 0..100 (when the study asks it)."""
    comment: str | None = field(default=None)
    """Free text (when the study asks it; may be empty)."""


def raw_tlx(tlx: Mapping[str, int]) -> float:
    """The raw TLX: the unweighted mean of the six subscales."""
    return sum(float(tlx[k]) for k in TLX_SCALES) / len(TLX_SCALES)


def check_tlx(tlx: Mapping[str, object]) -> str | None:
    """The reason ``tlx`` is not six valid ratings, or ``None``."""
    low, high = TLX_RANGE
    for name in TLX_SCALES:
        value = tlx.get(name)
        ok = isinstance(value, int) and not isinstance(value, bool)
        if not ok or not low <= value <= high or value % TLX_STEP:  # type: ignore[operator]
            return (
                f"workload scale {name} = {value!r}: rate each of {', '.join(TLX_SCALES)} "
                f"{low}..{high} in steps of {TLX_STEP}"
            )
    extra = sorted(set(tlx) - set(TLX_SCALES))
    if extra:
        return f"workload scale {extra[0]!r} is not a NASA-TLX subscale ({', '.join(TLX_SCALES)})"
    return None


def check_comment(text: object) -> str | None:
    """The reason ``text`` is not a comment that can be kept, or ``None``."""
    if not isinstance(text, str):
        return f"comment must be text, not {type(text).__name__}"
    if len(text) > MAX_COMMENT:
        return f"comment of {len(text)} characters is longer than {MAX_COMMENT}: shorten it"
    if "\x00" in text:
        return "comment holds a NUL character: remove it"
    return None
