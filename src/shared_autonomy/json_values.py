"""The JSON of the study database's JSON columns, an export's ``study.json`` and a power
analysis's files: standard JSON, non-finite floats included.

Python's :mod:`json` writes ``inf`` and ``nan`` as the bare tokens ``Infinity`` and ``NaN``,
which are not JSON: PostgreSQL refuses them (``invalid input syntax for type json``), and
settings hold such values (``SPPOConfig.target_kl = inf``: no KL stop), as do the statistics
of a rejected update (NaN losses). So a non-finite float is written as a one-key object
``{"__float__": "inf" | "-inf" | "nan"}`` and read back as the float; every other value is
written exactly as :func:`json.dumps` writes it (the first attempt, so finite values cost
nothing more). Reading also accepts the bare tokens, which SQLite databases written before
this module hold. Standard JSON is what other tools read: JavaScript's ``JSON.parse`` and R's
``jsonlite`` refuse the bare tokens.

A value's own one-key object ``{"__float__": x}`` (an environment's ``info``, say) is
escaped as ``{"__float__": {"__literal__": x}}``, so that it reads back as itself and not as
a float; only a value whose JSON contains the tag pays for that check.

>>> dumps({"target_kl": float("inf"), "lr": 0.001})
'{"target_kl": {"__float__": "inf"}, "lr": 0.001}'
>>> loads(dumps([float("-inf"), 1.5]))
[-inf, 1.5]
>>> loads('{"target_kl": Infinity}')   # as an earlier version wrote it
{'target_kl': inf}
>>> loads(dumps({"__float__": "inf"}))      # a value's own object that looks like the tag
{'__float__': 'inf'}
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from typing import Any

TAG = "__float__"
"""The key of the object that stands for a non-finite float."""
LITERAL = "__literal__"
"""The key that wraps what a value's own one-key ``{TAG: x}`` object held."""


def dumps(
    value: Any,
    *,
    indent: int | None = None,
    sort_keys: bool = False,
    default: Callable[[Any], Any] | None = None,
) -> str:
    """``value`` as standard JSON (non-finite floats tagged; see the module); ``indent``,
    ``sort_keys`` and ``default`` as :func:`json.dumps` takes them."""
    options: dict[str, Any] = {"indent": indent, "sort_keys": sort_keys, "default": default}
    try:
        text = json.dumps(value, allow_nan=False, **options)
    except ValueError:  # a non-finite float somewhere
        return json.dumps(_tagged(value), allow_nan=False, **options)
    # The tag can only be a key if its quoted name is in the text.
    if f'"{TAG}"' not in text:
        return text
    return json.dumps(_tagged(value), allow_nan=False, **options)


def loads(text: str | bytes) -> Any:
    """The value :func:`dumps` wrote (or :func:`json.dumps` with its bare tokens)."""
    return json.loads(text, object_hook=_untagged)


def _tagged(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return {TAG: "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")}
    if isinstance(value, dict):
        tagged = {key: _tagged(item) for key, item in value.items()}
        return {TAG: {LITERAL: tagged[TAG]}} if len(tagged) == 1 and TAG in tagged else tagged
    if isinstance(value, list | tuple):
        return [_tagged(item) for item in value]
    return value


def _untagged(obj: dict[str, Any]) -> Any:
    if len(obj) == 1 and TAG in obj:
        inner = obj[TAG]
        if inner in ("inf", "-inf", "nan"):
            return float(inner)
        if type(inner) is dict and len(inner) == 1 and LITERAL in inner:
            return {TAG: inner[LITERAL]}
    return obj


__all__ = ["LITERAL", "TAG", "dumps", "loads"]
