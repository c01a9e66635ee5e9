"""Calibration on target figures: search the population's parameters until simulated studies match.

A target is one figure of the study's per-episode metrics, ``EXP-1:satisfaction=0.423``: the
mean over participants of an experiment's metric at one LH step. Each target's metric moves one
population parameter, its **lever** (:data:`LEVERS` lists the choices, :data:`METRICS` the
defaults; ``--fit METRIC=PARAMETER`` picks another):

- ``satisfaction`` (and ``satisfaction_per_length``) moves ``arc_first_share`` by default, the
  share of people whose route slews along the ring before reaching in or out, as π0's does.
  Measured on the shipped π0 with every other behaviour fixed (leniency, overrides, slips and
  goal changes off), route style is what decides a person's EXP-1 satisfaction: 0.70–0.75 for
  each of the six object orders of a slew-first person, 0.25–0.30 for each of a reach-first
  person's (``leniency`` moves it far less, and at ``leniency`` 0 a population half of each
  style still rates 0.50). Alternatively ``leniency``: the chance of a +1 for an action that
  approaches the person's goal without being their own.
- ``override_rate`` (and ``override_rate_per_length``) moves ``override_propensity``: the
  chance of overriding an action judged −1.

The paper's EXP-1 gives one figure of each, so exactly two parameters are identified; the
other parameters (and the ranges' widths) are not, and stay documented choices. A range's
*centre* moves, its half-width kept (the base population's, by default
:class:`~shared_autonomy.operators.PopulationConfig`'s); a share moves itself. The optimiser is
Nelder–Mead (:func:`scipy.optimize.minimize`, bounded to [0, 1]) on the sum of squared
residuals, from the base population's values (a first simplex :data:`INITIAL_STEP` wide),
with at most ``max_evaluations`` evaluations.
Each evaluation runs, for every seed, a study of only what the targets need — their
experiments, ``lh_step + 1`` episodes (so the long-horizon update after each earlier episode
runs as in the full study), ``participants`` people — through
:func:`~shared_autonomy.study.runner.run_study`, into a temporary database. The seeds are the
same at every evaluation (common random numbers: the same people, the same episode draws), so
the objective is a deterministic function of the searched values, which are rounded to 3
decimals: the population written is exactly the one simulated.
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable, Sequence
from contextlib import nullcontext
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import minimize
from sqlalchemy import func, select

from shared_autonomy.channels import EXPERIMENTS, get_experiment
from shared_autonomy.errors import ConfigError
from shared_autonomy.operators.population import PopulationConfig
from shared_autonomy.pool import WorkerPool
from shared_autonomy.store import schema
from shared_autonomy.store.database import StudyStore
from shared_autonomy.study.config import SEED_LIMIT, StudyConfig

LEVERS: dict[str, tuple[str, ...]] = {
    "satisfaction": ("arc_first_share", "leniency"),
    "override_rate": ("override_propensity",),
    "satisfaction_per_length": ("arc_first_share", "leniency"),
    "override_rate_per_length": ("override_propensity",),
}
"""The metrics a target may name (columns of the ``episode`` table, rates in [0, 1]), each with
the population parameters that may be fitted to it, the default first (see the module)."""

METRICS: dict[str, str] = {metric: levers[0] for metric, levers in LEVERS.items()}
"""Each metric's default lever."""

RENAMED_METRICS: dict[str, str] = {
    "overrides": "override_rate",
    "overrides_per_length": "override_rate_per_length",
}
"""Metric names of earlier versions (before issue 16's vocabulary): old → today's, named in
the refusal of an old name."""


@dataclass(frozen=True)
class Target:
    """One figure to match: ``metric`` of ``experiment`` at the search's LH step."""

    experiment: str
    metric: str
    value: float

    def __post_init__(self) -> None:
        if self.experiment not in EXPERIMENTS:
            raise ConfigError(
                f"target {self}: experiment {self.experiment!r} is unknown; choose one of: "
                + ", ".join(EXPERIMENTS)
            )
        if self.metric not in METRICS:
            raise ConfigError(f"target {self}: {_unknown_metric(self.metric)}")
        if not (isinstance(self.value, int | float) and 0.0 <= self.value <= 1.0):
            raise ConfigError(f"target {self}: value {self.value!r} must be a rate in [0, 1]")

    def __str__(self) -> str:
        return f"{self.experiment}:{self.metric}={self.value!r}"


INITIAL_STEP = 0.2
"""Size of the first simplex along each centre: the objective is piecewise constant (a coin
of a simulated person flips at a threshold), and a small first step can sit on one plateau."""

PAPER_EXP1 = (Target("EXP-1", "satisfaction", 0.423), Target("EXP-1", "override_rate", 0.073))
"""The paper's EXP-1 at LH step 1 (means of its 10 people): the default targets."""


def parse_target(text: str) -> Target:
    """``EXP-1:satisfaction=0.423`` as a :class:`Target`.

    >>> parse_target("exp1:override_rate=0.073")
    Target(experiment='EXP-1', metric='override_rate', value=0.073)

    Raises:
        ConfigError: malformed, an unknown experiment or metric, or a value outside [0, 1].
    """
    shape = "give EXPERIMENT:METRIC=VALUE, e.g. EXP-1:satisfaction=0.423"
    head, equals, number = text.partition("=")
    experiment, colon, metric = head.partition(":")
    if not equals or not colon:
        raise ConfigError(f"--target {text!r} is malformed: {shape}")
    try:
        name = get_experiment(experiment).name
    except ConfigError:
        raise ConfigError(
            f"--target {text!r}: experiment {experiment.strip()!r} is unknown; choose one of: "
            + ", ".join(EXPERIMENTS)
        ) from None
    metric = metric.strip()
    if metric not in METRICS:
        raise ConfigError(f"--target {text!r}: {_unknown_metric(metric)}")
    try:
        value = float(number)
    except ValueError:
        raise ConfigError(f"--target {text!r}: value {number.strip()!r} is not a number") from None
    if not (0.0 <= value <= 1.0):  # also refuses nan
        raise ConfigError(
            f"--target {text!r}: value {value:g} is outside [0, 1]; {metric} is a rate per "
            "action shown"
        )
    return Target(name, metric, value)


def _unknown_metric(metric: str) -> str:
    """Why ``metric`` is refused: renamed since (and its name today), or unknown."""
    if metric in RENAMED_METRICS:
        return f"metric {metric!r} is now called {RENAMED_METRICS[metric]!r}: use that name"
    return f"metric {metric!r} is unknown; choose one of: " + ", ".join(METRICS)


@dataclass(frozen=True)
class SearchConfig:
    """What to match and how much simulation each evaluation may use."""

    targets: tuple[Target, ...] = PAPER_EXP1
    lh_step: int = 1
    """LH step the targets are figures of (paper: 1, the first after the warm-up)."""
    participants: int = 30
    """Simulated people per seed (the paper had 10; more lowers the objective's noise)."""
    seeds: tuple[int, ...] = (0, 1, 2)
    """Study seeds, the same at every evaluation (common random numbers)."""
    max_evaluations: int = 40
    """Distinct simulated points at most (a point Nelder–Mead comes back to is answered from
    the ones already simulated and not counted)."""
    fit: tuple[tuple[str, str], ...] = ()
    """``(metric, parameter)`` pairs choosing a lever other than the metric's default
    (:data:`LEVERS`), e.g. ``(("satisfaction", "leniency"),)``."""
    workers: int = 1
    """Seeds simulated at once (separate processes); the result does not depend on it."""
    base: StudyConfig = field(default_factory=StudyConfig)
    """Layout, policy, learning settings and the population whose other fields are kept."""

    def __post_init__(self) -> None:
        if not self.targets:
            raise ConfigError("targets is empty: give at least one --target")
        keys = [(t.experiment, t.metric) for t in self.targets]
        for key in keys:
            if keys.count(key) > 1:
                raise ConfigError(f"--target {key[0]}:{key[1]} is given twice: give each once")
        for name, low in (("lh_step", 0), ("participants", 1), ("max_evaluations", 1)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                flag = "--maxfev" if name == "max_evaluations" else "--" + name.replace("_", "-")
                raise ConfigError(f"{flag} {value!r} must be an integer >= {low}")
        if self.workers < 1:
            raise ConfigError(f"--workers {self.workers} must be at least 1")
        chosen = [metric for metric, _ in self.fit]
        for metric, parameter in self.fit:
            if metric not in LEVERS:
                raise ConfigError(f"--fit {metric}={parameter}: {_unknown_metric(metric)}")
            if parameter not in LEVERS[metric]:
                raise ConfigError(
                    f"--fit {metric}={parameter}: {parameter!r} cannot be fitted to {metric}; "
                    "choose one of: " + ", ".join(LEVERS[metric])
                )
            if chosen.count(metric) > 1:
                raise ConfigError(f"--fit {metric} is given twice: give each metric once")
            if metric not in {t.metric for t in self.targets}:
                raise ConfigError(
                    f"--fit {metric}={parameter}: no --target names {metric}; give one, or "
                    "drop this --fit"
                )
        if (
            not self.seeds
            or len(set(self.seeds)) != len(self.seeds)
            or min(self.seeds) < 0
            or max(self.seeds) >= SEED_LIMIT
        ):
            raise ConfigError(
                f"--seeds {','.join(map(str, self.seeds))!r} must be distinct integers from 0 "
                "to 2**63 - 1 (study seeds), e.g. 0,1,2"
            )

    def lever(self, metric: str) -> str:
        """The population parameter fitted to ``metric``: the ``fit`` choice, else the default."""
        return dict(self.fit).get(metric, METRICS[metric])

    @property
    def searched(self) -> tuple[str, ...]:
        """The population parameters the targets identify, in a fixed order."""
        wanted = {self.lever(t.metric) for t in self.targets}
        order = dict.fromkeys(p for levers in LEVERS.values() for p in levers)
        return tuple(p for p in order if p in wanted)

    @property
    def levers_given(self) -> tuple[tuple[str, str], ...]:
        """The ``fit`` choices that differ from the defaults (what a command must spell out)."""
        return tuple((m, p) for m, p in self.fit if METRICS[m] != p)

    @property
    def experiments(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(t.experiment for t in self.targets))

    def population(self, centres: Sequence[float]) -> PopulationConfig:
        """The base population with the searched ranges' centres, and shares, moved to
        ``centres`` (3 decimals, in [0, 1])."""
        ranges = self.base.population.ranges()
        moved: dict[str, Any] = {}
        for name, centre in zip(self.searched, centres, strict=True):
            c = min(1.0, max(0.0, round(float(centre), 3)))
            if name not in ranges:  # a share
                moved[name] = c
                continue
            low, high = ranges[name]
            half = (high - low) / 2
            moved[name] = (round(max(0.0, c - half), 3), round(min(1.0, c + half), 3))
        return replace(self.base.population, **moved)

    def start(self) -> list[float]:
        """The searched values of the base population: the ranges' centres, the shares."""
        return [searched_value(self.base.population, p) for p in self.searched]

    def study(self, population: PopulationConfig, seed: int) -> StudyConfig:
        """The study one evaluation runs for ``seed``."""
        return replace(
            self.base.with_overrides(
                experiments=self.experiments,
                episodes=self.lh_step + 1,
                participants=self.participants,
                seed=seed,
            ),
            population=population,
        )


def searched_value(population: PopulationConfig, name: str) -> float:
    """What the search moves of parameter ``name``: a range's centre, or a share itself."""
    ranges = population.ranges()
    if name in ranges:
        return sum(ranges[name]) / 2
    return float(getattr(population, name))


def searched_text(population: PopulationConfig, name: str) -> str:
    """Parameter ``name`` of ``population`` as it is written: ``[low, high]`` or the share."""
    ranges = population.ranges()
    return str(list(ranges[name])) if name in ranges else repr(getattr(population, name))


@dataclass(frozen=True)
class Evaluation:
    """One point of the search: the ranges tried and what the simulated studies gave."""

    index: int
    population: PopulationConfig
    simulated: tuple[float, ...]
    """Per target, the mean over seeds of the mean over participants."""
    objective: float
    """Σ (simulated − target)²."""


@dataclass(frozen=True)
class SearchResult:
    settings: SearchConfig
    best: Evaluation
    evaluations: tuple[Evaluation, ...]
    message: str
    """The optimiser's own account of why it stopped."""

    @property
    def population(self) -> PopulationConfig:
        return self.best.population

    @property
    def residuals(self) -> tuple[float, ...]:
        """Simulated − target, per target, at the best evaluation."""
        return tuple(
            s - t.value for s, t in zip(self.best.simulated, self.settings.targets, strict=True)
        )


def episode_means(db: str | Path, lh_step: int) -> dict[tuple[str, str], float]:
    """Mean over participants of each metric, per experiment, at ``lh_step``."""
    store = StudyStore(db, create=False)
    episode = schema.Episode
    columns = [func.avg(getattr(episode, m)) for m in METRICS]
    try:
        with store.session() as s:
            rows = s.execute(
                select(schema.Run.experiment, *columns)
                .join(episode, episode.run_id == schema.Run.id)
                .where(episode.lh_step == lh_step, episode.status == "complete")
                .group_by(schema.Run.experiment)
            ).all()
    finally:
        store.close()
    return {
        (row[0], metric): float(value)
        for row in rows
        for metric, value in zip(METRICS, row[1:], strict=True)
        if value is not None
    }


def simulate_seed(
    settings: SearchConfig, population: PopulationConfig, seed: int, under: str | None = None
) -> list[float]:
    """The targets' figures in one simulated study (a temporary database, removed after;
    inside the folder ``under`` when given, which the caller removes even when a worker was
    ended before it could clean up)."""
    from shared_autonomy.study.runner import run_study

    with tempfile.TemporaryDirectory(prefix="shared-autonomy-calibrate-", dir=under) as folder:
        db = Path(folder) / "study.sqlite"
        run_study(settings.study(population, seed), db, workers=1)
        means = episode_means(db, settings.lh_step)
    missing = [t for t in settings.targets if (t.experiment, t.metric) not in means]
    if missing:
        raise ConfigError(f"the simulated study has no complete episode for target {missing[0]}")
    return [means[(t.experiment, t.metric)] for t in settings.targets]


def calibrate_to_targets(
    settings: SearchConfig,
    on_evaluation: Callable[[Evaluation], None] | None = None,
    on_start: Callable[[], None] | None = None,
) -> SearchResult:
    """Search the searched ranges' centres (see the module); ``on_evaluation`` sees each point.

    ``on_start`` is called once the workers are up, before the first evaluation: a progress
    display started then (with its refresh thread) leaves the workers forked rather than
    spawned (:mod:`shared_autonomy.pool`)."""
    settings.study(settings.base.population, settings.seeds[0])  # a bad base fails before work
    workers = min(settings.workers, len(settings.seeds))
    # Leaving the pool on an exception (Ctrl-C, a failed simulation) ends its processes at once.
    # The workers' databases go in one folder of this process's, removed here even when the
    # pool's processes are ended mid-study (Ctrl-C), before their own clean-up could run.
    with (
        tempfile.TemporaryDirectory(prefix="shared-autonomy-calibrate-") as under,
        WorkerPool(workers) if workers > 1 else nullcontext() as pool,
    ):
        if on_start is not None:
            on_start()
        return _search(settings, pool, on_evaluation, under)


def _search(
    settings: SearchConfig,
    pool: WorkerPool | None,
    on_evaluation: Callable[[Evaluation], None] | None,
    under: str | None = None,
) -> SearchResult:
    evaluations: list[Evaluation] = []
    seen: dict[PopulationConfig, Evaluation] = {}

    def objective(x: NDArray[np.float64]) -> float:
        population = settings.population(x.tolist())
        if population in seen:  # Nelder–Mead may come back to a point: the answer is the same
            return seen[population].objective
        if len(evaluations) >= settings.max_evaluations:
            raise _BudgetSpent
        if pool is None:
            runs = [simulate_seed(settings, population, s, under) for s in settings.seeds]
        else:
            futures = [
                pool.submit(simulate_seed, settings, population, s, under) for s in settings.seeds
            ]
            runs = [f.result() for f in futures]
        simulated = tuple(float(v) for v in np.mean(runs, axis=0))
        value = sum((s - t.value) ** 2 for s, t in zip(simulated, settings.targets, strict=True))
        point = Evaluation(len(evaluations) + 1, population, simulated, float(value))
        evaluations.append(point)
        seen[population] = point
        if on_evaluation is not None:
            on_evaluation(point)
        return float(value)

    start = np.array(settings.start())
    simplex = [start]
    for i in range(len(start)):
        vertex = start.copy()
        vertex[i] += INITIAL_STEP if start[i] + INITIAL_STEP <= 1.0 else -INITIAL_STEP
        simplex.append(vertex)
    try:
        outcome = minimize(
            objective,
            start,
            method="Nelder-Mead",
            bounds=[(0.0, 1.0)] * len(start),
            options={
                # The budget is of distinct points (``_BudgetSpent``); scipy's own count
                # includes the points answered from ``seen`` and only guards against cycling.
                "maxfev": REVISIT_ALLOWANCE * settings.max_evaluations,
                "initial_simplex": np.array(simplex),
                "xatol": 5e-4,
                "fatol": 1e-7,
            },
        )
        message = str(outcome.message)
    except _BudgetSpent:
        message = f"the budget of {settings.max_evaluations} distinct evaluations is spent"
    best = min(evaluations, key=lambda e: (e.objective, e.index))
    return SearchResult(settings, best, tuple(evaluations), message)


REVISIT_ALLOWANCE = 10
"""scipy's ``maxfev`` as a multiple of the distinct-evaluation budget: Nelder–Mead's calls,
including the points it comes back to (answered without a simulation)."""


class _BudgetSpent(Exception):
    """The search asked for a new point after ``max_evaluations`` distinct ones."""
