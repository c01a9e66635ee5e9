"""The type check every typed settings dataclass gets from a study file.

A study file's tables become the settings dataclasses (``SPPOConfig``, ``BufferConfig``, the
arbitrations' configs, …) by keyword. Their own checks compare values; a value of the wrong
type (``learning_rate = "1e-3"``, ``confidence_low = true``) would reach those comparisons and
fail there with Python's words, or pass as a number (``True`` is 1). :func:`check_types` names
the field, the value and the type it must be; the study file's reader calls it where building
the class failed with Python's words, and after it was built (a bool it let through). A class's
own :class:`ConfigError` is kept: it names the field already.

>>> from dataclasses import dataclass
>>> @dataclass
... class Example:
...     rate: float = 0.1
...     steps: int = 3
...     fast: bool = False
>>> check_types(Example, {"rate": 2, "steps": 4}, "[example]")   # an integer is a number
>>> check_types(Example, {"rate": "0.2"}, "[ex]")
Traceback (most recent call last):
...
shared_autonomy.errors.ConfigError: [ex] field 'rate' = '0.2' must be a number (write it unquoted)
>>> check_types(Example, {"steps": True}, "[example]")
Traceback (most recent call last):
...
shared_autonomy.errors.ConfigError: [example] field 'steps' = True must be an integer
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import fields

from shared_autonomy.errors import ConfigError

_WANTED = {
    "float": ("a number", (int, float)),
    "int": ("an integer", (int,)),
    "bool": ("true or false", (bool,)),
    "str": ("a string", (str,)),
}
"""The annotations checked here (fields of other types are left to the class's own check)."""


def check_types(cls: type, values: Mapping[str, object], where: str, prefix: str = "") -> None:
    r"""Raise :class:`ConfigError` for the first of ``values`` whose type is not its field's
    (``float``: a number, not a bool; ``int``: an integer, not a bool; ``bool``; ``str``):
    "``where`` field '``prefix``\ key' = value must be …"."""
    types = {f.name: str(f.type) for f in fields(cls)}
    for key, value in values.items():
        wanted = _WANTED.get(types.get(key, ""))
        if wanted is None:
            continue
        words, accepted = wanted
        if isinstance(value, accepted) and (bool in accepted or not isinstance(value, bool)):
            continue
        hint = " (write it unquoted)" if isinstance(value, str) and words != "a string" else ""
        raise ConfigError(f"{where} field '{prefix}{key}' = {value!r} must be {words}{hint}")
