"""Errors in the words of the command line: a setting's name replaced by the flag that set it.

The settings' own checks name their fields (``study field 'participants'``,
``PretrainConfig.total_steps``), right for a study file or Python; a value given as a flag is
named by that flag, which the user typed.

>>> str(renamed(ConfigError("study field 'episodes' = 0 must be >= 1"),
...             {"study field 'episodes'": "--episodes"}))
'--episodes 0 must be >= 1'
"""

from __future__ import annotations

from collections.abc import Mapping

from shared_autonomy.errors import ConfigError


def renamed(error: ConfigError, names: Mapping[str, str]) -> ConfigError:
    """``error`` with the first of ``names`` (setting → flag) its message begins with replaced
    by the flag; ``error`` itself when it names none of them."""
    message = str(error)
    for setting, flag in names.items():
        if message.startswith(setting):
            rest = message[len(setting) :]
            return type(error)(flag + (" " + rest[3:] if rest.startswith(" = ") else rest))
    return error
