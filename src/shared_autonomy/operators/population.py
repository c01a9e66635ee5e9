"""A population of simulated participants drawn from one seed.

Each participant gets a preferred object order drawn uniformly from all orders (so the base
policy's habit matches it only by chance), a route style, and behaviour parameters drawn
from the ranges of :class:`PopulationConfig`. The same seed gives the same people.

The two parameters that decide the paper's EXP-1 figures — ``arc_first_share``
(satisfaction) and ``override_propensity`` (overrides) — have defaults from
``shared-autonomy calibrate`` on the paper's EXP-1 at LH step 1 alone
(:mod:`shared_autonomy.calibration`); the other ranges are documented choices, and every
other cell of the paper's Tables 4–5 is a held-out check of the model.

>>> people = draw_population(3, n_objects=3, seed=0)
>>> [p.name for p in people]
['P01', 'P02', 'P03']
>>> people == draw_population(3, n_objects=3, seed=0)
True
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

import numpy as np

from shared_autonomy.errors import ConfigError
from shared_autonomy.operators.simulated import OperatorParams, SimulatedOperator

Range = tuple[float, float]


@dataclass(frozen=True)
class PopulationConfig:
    """Ranges the participants' parameters are drawn from, uniformly."""

    leniency: Range = (0.0, 0.2)
    """Chance of a +1 for an approaching action that is not the person's own: mostly strict
    people, up to one such +1 in five (a documented choice; it was the lever of an earlier
    calibration, which ended on its lower bound 0 with EXP-1's satisfaction still 0.10 too
    high — see :data:`arc_first_share`)."""
    override_propensity: Range = (0.001, 0.051)
    """Chance of overriding an action judged −1 (calibrated with ``arc_first_share``: ``shared-
    autonomy calibrate --out population.toml --workers 2``, the paper's EXP-1 at LH step 1;
    override-rate residual +0.001; remade when π0's start prior became the paper's, and again
    after the operator model's fixes, where the search from these values found none better). Most
    of EXP-1's overrides are the sure ones that break a repeated proposal, so the propensity
    is lower than the paper's one in eight."""
    arc_first_share: float = 0.306
    """Share of people who slew along the ring before reaching in or out (calibrated on the
    paper's EXP-1 satisfaction at LH step 1, residual −0.005): route style decides how much a
    person likes the shipped π0's moves, which slew first (EXP-1 satisfaction 0.70–0.75 for a
    slew-first person, 0.25–0.30 for a reach-first one, whatever their object order)."""
    rationality: Range = (2.0, 6.0)
    """Boltzmann coefficient of direct actions."""
    feedback_noise: Range = (0.0, 0.06)
    """Rating flip rate: slips of the thumb, up to 6 %."""
    mistake_rate: Range = (0.0, 0.04)
    goal_change_rate: Range = (0.0, 0.2)
    direct_rate: Range = (1.0, 1.0)
    """Chance of giving a direct action in a window the protocol opens (1: at every one, as
    the paper's people steered at each plan start). ``calibrate --from-db`` fits it from the
    people's windows. A range of one value draws nothing (the default's people are those
    drawn before it existed)."""
    skip_rate: Range = (0.0, 0.0)
    """Chance of leaving an autonomous action unrated (skipped feedback, one of the SPEC's
    documented irrationalities): none by default, since the paper's people rated every action
    (§6.3). Like ``direct_rate``, a range of one value draws nothing."""
    myopia: Range = (0.0, 0.0)
    """Chance per plan of heading for the nearest standing object instead of the next one of
    the person's own order (myopia): none by default; a range of one value draws nothing."""

    def __post_init__(self) -> None:
        for item in fields(self):
            value = getattr(self, item.name)
            if item.name.endswith("_share"):
                if not (isinstance(value, int | float) and 0.0 <= value <= 1.0):
                    raise ConfigError(
                        f"population field '{item.name}' = {value!r} must be a share in [0, 1]"
                    )
                continue
            _check_range(item.name, value)

    def settings(self) -> dict[str, object]:
        """The fields as a study's settings keep them: those added later (``direct_rate``,
        ``skip_rate``, ``myopia``) only when they are not the default, so that studies stored
        before they existed resume (their people had the default)."""
        kept = asdict(self)
        for name in LATER_FIELDS:
            if getattr(self, name) == getattr(PopulationConfig, name):
                del kept[name]
        return kept

    def ranges(self) -> dict[str, Range]:
        """The ``(low, high)`` fields by name."""
        return {
            f.name: getattr(self, f.name) for f in fields(self) if not f.name.endswith("_share")
        }


LATER_FIELDS = ("direct_rate", "skip_rate", "myopia")
"""Fields added after studies were stored: drawn last, and only from a range of two values,
so that the default draws what it drew before they existed."""

_UPPER = {"rationality": math.inf}


def _check_range(name: str, value: object) -> None:
    upper = _UPPER.get(name, 1.0)
    bound = "a finite high" if math.isinf(upper) else f"high <= {upper}"
    fix = f"give [low, high] with 0 <= low <= high, {bound}"
    if not (isinstance(value, tuple | list) and len(value) == 2):
        raise ConfigError(f"population field '{name}' = {value!r} is not a range: {fix}")
    low, high = value
    numbers = all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
    if not numbers or not (0.0 <= low <= high <= upper) or not math.isfinite(high):
        raise ConfigError(f"population field '{name}' = {list(value)!r}: {fix}")


@dataclass(frozen=True)
class Participant:
    """One simulated participant: a name, a seed and behaviour parameters."""

    name: str
    seed: int
    params: OperatorParams

    def operator(self) -> SimulatedOperator:
        """A fresh operator with this participant's behaviour."""
        return SimulatedOperator(self.params, name=self.name, seed=self.seed)


def draw_population(
    n: int, n_objects: int, seed: int = 0, config: PopulationConfig | None = None
) -> list[Participant]:
    """``n`` participants for a layout with ``n_objects`` objects, all drawn from ``seed``."""
    if n < 1:
        raise ConfigError(f"participants = {n} must be at least 1")
    if n_objects < 1:
        raise ConfigError(f"n_objects = {n_objects} must be at least 1")
    config = config or PopulationConfig()
    rng = np.random.default_rng([seed, 0x5EED])
    people = []
    for index in range(n):

        def between(bounds: Range) -> float:
            return float(rng.uniform(*bounds))

        params = OperatorParams(
            leniency=between(config.leniency),
            override_propensity=between(config.override_propensity),
            arc_first=bool(rng.random() < config.arc_first_share),
            rationality=between(config.rationality),
            feedback_noise=between(config.feedback_noise),
            mistake_rate=between(config.mistake_rate),
            goal_change_rate=between(config.goal_change_rate),
            order=tuple(int(k) for k in rng.permutation(n_objects)),
        )
        later: dict[str, Any] = {}
        for name in LATER_FIELDS:  # drawn last: a range of one value draws nothing
            low, high = getattr(config, name)
            later[name] = low if low == high else between((low, high))
        params = replace(params, **later)
        people.append(Participant(f"P{index + 1:02d}", int(rng.integers(0, 2**31 - 1)), params))
    return people
