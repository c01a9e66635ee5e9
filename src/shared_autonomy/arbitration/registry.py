"""Arbitrations by name, with their typed settings (a study file's ``arbitration`` key)."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import fields
from typing import Any

from shared_autonomy.arbitration.adapting import Adapting, AdaptingMarginal, AdaptingMarginalConfig
from shared_autonomy.arbitration.base import Arbitration, NoArbitration
from shared_autonomy.arbitration.blend import BlendConfig, PolicyBlending
from shared_autonomy.arbitration.copilot import CopilotConfig, QThresholdCopilot
from shared_autonomy.arbitration.hindsight import HindsightConfig, HindsightOptimisation
from shared_autonomy.arbitration.route import RouteAware
from shared_autonomy.arbitration.values import goal_values, task_values
from shared_autonomy.env.layout import Layout
from shared_autonomy.errors import ConfigError
from shared_autonomy.settings import check_types

SETTINGS: dict[str, type[Any] | None] = {
    "none": None,
    "adapting": None,
    "adapting-marginal": AdaptingMarginalConfig,
    "blend": BlendConfig,
    "hindsight": HindsightConfig,
    "copilot": CopilotConfig,
    "route": None,
}
"""Every arbitration's name and its settings class (``None``: it has none of its own; the
paper's method reads the study's ``[inference]`` settings through the SH step)."""

ARBITRATIONS: tuple[str, ...] = tuple(SETTINGS)

_BUILDERS: dict[str, Callable[[Layout, Any], Arbitration]] = {
    "none": lambda layout, config: NoArbitration(),
    "adapting": lambda layout, config: Adapting(),
    "adapting-marginal": lambda layout, config: AdaptingMarginal(config),
    "blend": lambda layout, config: PolicyBlending(goal_values(layout), config),
    "hindsight": lambda layout, config: HindsightOptimisation(goal_values(layout), config),
    "copilot": lambda layout, config: QThresholdCopilot(task_values(layout), config),
    "route": lambda layout, config: RouteAware(goal_values(layout)),
}


def settings_of(name: str, values: Mapping[str, object] | None = None) -> Any:
    """The typed settings of arbitration ``name`` from ``values`` (a study file's table)."""
    if name not in SETTINGS:
        raise ConfigError(f"arbitration {name!r} is unknown; choose one of: " + ", ".join(SETTINGS))
    cls = SETTINGS[name]
    values = dict(values or {})
    if cls is None:
        if values:
            raise ConfigError(f"arbitration {name!r} has no settings; got {sorted(values)}")
        return None
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise ConfigError(
            f"arbitration {name!r}: unknown setting {unknown[0]!r}; allowed: "
            + ", ".join(sorted(known))
        )
    where = f"arbitration {name!r}:"
    try:
        built = cls(**values)
    except ConfigError:  # its own message names the field
        raise
    except (TypeError, ValueError):
        check_types(cls, values, where)  # a wrong type, named
        raise
    check_types(cls, values, where)  # one the class let through (a bool as a number)
    return built


def make(name: str, layout: Layout, **values: object) -> Arbitration:
    """The arbitration called ``name`` for ``layout``, its settings from ``values``."""
    return _BUILDERS[name](layout, settings_of(name, values))
