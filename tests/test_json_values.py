"""The JSON codec of the database's JSON columns and the exports: standard JSON whatever the
value holds, read back as that value."""

from __future__ import annotations

import json
import math
from typing import Any

from hypothesis import given, settings
from hypothesis import strategies as st

from shared_autonomy import json_values

# Strings and keys that look like the tokens and the tag, beside arbitrary text.
TRICKY = st.sampled_from(
    ["NaN", "Infinity", "-Infinity", "__float__", "__literal__", '"NaN"', "a\\", 'b\\"NaN', "inf"]
)
TEXT = TRICKY | st.text(max_size=8)
VALUES = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | TEXT,
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(TEXT, inner, max_size=4),
    max_leaves=20,
)


def _refuse(token: str) -> None:
    raise AssertionError(f"{token} is not standard JSON")


def _same(a: Any, b: Any) -> bool:
    """Equal, NaN equal to NaN."""
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (math.isnan(a) and math.isnan(b))
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return type(a) is type(b) and a == b


@settings(max_examples=300, deadline=None)
@given(VALUES, st.booleans())
def test_any_value_is_written_as_standard_json_and_read_back_as_itself(
    value: Any, sort_keys: bool
) -> None:
    text = json_values.dumps(value, sort_keys=sort_keys)
    json.loads(text, parse_constant=_refuse)
    assert _same(json_values.loads(text), value)
    # A finite value's text is json.dumps's own (what earlier versions stored).
    if '"__float__"' not in text:
        assert text == json.dumps(value, sort_keys=sort_keys)


@settings(max_examples=100, deadline=None)
@given(VALUES)
def test_an_indented_text_reads_back_as_the_value(value: Any) -> None:
    text = json_values.dumps(value, indent=2)
    json.loads(text, parse_constant=_refuse)
    assert _same(json_values.loads(text), value)
