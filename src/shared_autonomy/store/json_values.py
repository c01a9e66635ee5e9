"""The JSON of the study database's JSON columns: standard JSON, non-finite floats included.

Python's :mod:`json` writes ``inf`` and ``nan`` as the bare tokens ``Infinity`` and ``NaN``,
which are not JSON: PostgreSQL refuses them (``invalid input syntax for type json``), and
settings hold such values (``SPPOConfig.target_kl = inf``: no KL stop), as do the statistics
of a rejected update (NaN losses). So a non-finite float is written as a one-key object
``{"__float__": "inf" | "-inf" | "nan"}`` and read back as the float; every other value is
written exactly as :func:`json.dumps` writes it (the first attempt, so finite values cost
nothing more). Reading also accepts the bare tokens, which SQLite databases written before
this module hold.

>>> dumps({"target_kl": float("inf"), "lr": 0.001})
'{"target_kl": {"__float__": "inf"}, "lr": 0.001}'
>>> loads(dumps([float("-inf"), 1.5]))
[-inf, 1.5]
>>> loads('{"target_kl": Infinity}')   # as an earlier version wrote it
{'target_kl': inf}
"""

from __future__ import annotations

import json
import math
from typing import Any

TAG = "__float__"
"""The key of the object that stands for a non-finite float."""


def dumps(value: Any) -> str:
    """``value`` as standard JSON (non-finite floats tagged; see the module)."""
    try:
        return json.dumps(value, allow_nan=False)
    except ValueError:  # a non-finite float somewhere
        return json.dumps(_tagged(value), allow_nan=False)


def loads(text: str | bytes) -> Any:
    """The value :func:`dumps` wrote (or :func:`json.dumps` with its bare tokens)."""
    return json.loads(text, object_hook=_untagged)


def _tagged(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return {TAG: "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")}
    if isinstance(value, dict):
        return {key: _tagged(item) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return [_tagged(item) for item in value]
    return value


def _untagged(obj: dict[str, Any]) -> Any:
    if len(obj) == 1 and TAG in obj and obj[TAG] in ("inf", "-inf", "nan"):
        return float(obj[TAG])
    return obj


__all__ = ["TAG", "dumps", "loads"]
