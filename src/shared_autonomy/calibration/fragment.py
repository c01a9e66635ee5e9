"""The calibration's output: a ``[population]`` section for a study file, with its provenance.

The file is a valid study file on its own (``shared-autonomy study --study population.toml``,
or paste the section into a study file of your own); the comment header says which targets
or which people it was fitted to, the fit's residuals or per-person values, and the command
that remade it.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from shared_autonomy import __version__
from shared_autonomy.errors import ConfigError
from shared_autonomy.files import check_out, replacing
from shared_autonomy.operators.population import PopulationConfig
from shared_autonomy.study.config import load_study_config

from .likelihood import RATIONALITY_BOUNDS, FittedPerson
from .people import MARGIN, WIDEN, PeopleFit
from .targets import SearchResult, searched_text


def _toml(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, tuple | list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    return repr(value)  # a float's repr reads back as the same float, in TOML too


def population_section(population: PopulationConfig) -> str:
    """``[population]`` with every field of ``population`` (those added later, e.g.
    ``direct_rate``, only when not the default: :meth:`PopulationConfig.settings`, so the file
    reads in earlier versions)."""
    lines = ["[population]"]
    lines += [f"{name} = {_toml(value)}" for name, value in population.settings().items()]
    return "\n".join(lines) + "\n"


def python_defaults(population: PopulationConfig, names: Sequence[str]) -> list[str]:
    """The fields ``names`` as :class:`PopulationConfig` default lines (to paste in its source)."""
    ranges = population.ranges()
    return [
        f"{name}: Range = ({ranges[name][0]!r}, {ranges[name][1]!r})"
        if name in ranges
        else f"{name}: float = {getattr(population, name)!r}"
        for name in names
    ]


MARK = "# Simulated participants "
"""How the file :func:`write_fragment` writes begins (both headers' first line)."""


def check_replaceable(path: str | Path) -> Path:
    """``path`` as the calibration's output, refused before any work if it is some other file:
    a calibration replaces only its own earlier output (never a study file, a database, …).

    Raises:
        ConfigError: ``path`` cannot be written, or it holds something else.
    """
    out = check_out(path)
    if out.exists():
        try:
            with out.open("rb") as handle:
                start = handle.read(len(MARK.encode()))
        except OSError as error:
            raise ConfigError(f"--out {str(out)!r}: cannot read it ({error})") from None
        if start != MARK.encode():
            raise ConfigError(
                f"--out {str(out)!r} exists and is not a calibration's output (it does not "
                f"begin {MARK.strip()!r}): give a new file name; calibrate replaces only its "
                "own earlier output, never a study file or a database"
            )
    return out


def write_fragment(path: str | Path, header: Sequence[str], population: PopulationConfig) -> str:
    """Write the commented section to ``path`` (atomically) and check it loads; return the text.

    Raises:
        ConfigError: ``path`` cannot be written, or holds something other than a calibration's
            output (:func:`check_replaceable`).
    """
    out = check_replaceable(path)
    text = "".join(f"# {line}".rstrip() + "\n" for line in header)
    text += population_section(population)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        with replacing(out) as partial:  # open() keeps the umask's mode
            partial.write_text(text, encoding="utf-8")
    except OSError as error:
        raise ConfigError(f"--out {str(out)!r}: cannot write the file ({error})") from None
    if load_study_config(out).population != population:  # the file must say what was fitted
        raise ConfigError(f"--out {str(out)!r}: the written section does not read back the same")
    return text


def targets_header(result: SearchResult, command: str) -> list[str]:
    """Provenance of a search on target figures."""
    settings = result.settings
    base = settings.base.population.ranges()
    moved = [p for p in settings.searched if p in base]
    shares = [p for p in settings.searched if p not in base]
    halves = ", ".join(f"{(base[p][1] - base[p][0]) / 2:.3g}" for p in moved)
    what = [f"the centres of {', '.join(moved)} (half-widths {halves} kept)"] if moved else []
    what += [", ".join(shares)] if shares else []
    levers = ", ".join(f"{t.metric} -> {settings.lever(t.metric)}" for t in settings.targets)
    residuals = [
        f"{t.experiment} {t.metric}: target {t.value!r}, simulated {s:.4f}, residual {r:+.4f}"
        for t, s, r in zip(settings.targets, result.best.simulated, result.residuals, strict=True)
    ]
    return [
        f"Simulated participants calibrated on target figures by shared-autonomy {__version__}.",
        f"command: {command}",
        f"targets at LH step {settings.lh_step}: " + ", ".join(map(str, settings.targets)),
        f"searched: {' and '.join(what)} ({levers}), "
        f"Nelder-Mead, {len(result.evaluations)} evaluations of at most "
        f"{settings.max_evaluations} ({result.message})",
        f"each evaluation: {settings.participants} participants x seeds "
        f"{','.join(map(str, settings.seeds))}, {settings.lh_step + 1} episodes of "
        f"{', '.join(settings.experiments)}",
        "fitted: "
        + ", ".join(f"{p} = {searched_text(result.population, p)}" for p in settings.searched),
        "residuals (simulated - target, mean of the seeds):",
        *[f"    {line}" for line in residuals],
        "as PopulationConfig defaults (src/shared_autonomy/operators/population.py):",
        *[f"    {line}" for line in python_defaults(result.population, settings.searched)],
        "",
    ]


def _value(name: str, value: float) -> str:
    if name != "rationality":
        return f"{name} {value:.3f}"
    at_bound = value >= RATIONALITY_BOUNDS[1] - 1e-6
    note = " (the fit's bound: each direct action the best)" if at_bound else ""
    return f"{name} {value:.2f}{note}"


def _person_line(person: FittedPerson) -> str:
    route = "unknown" if person.arc_first is None else str(person.arc_first).lower()
    values = ", ".join(_value(name, value) for name, value in person.values().items())
    unique = "unique" if person.tied == 1 else f"{person.tied} tied"
    return (
        f"{person.name}: order {list(person.order)}, arc_first {route}, {values or 'no values'}; "
        f"{person.proposals} proposals, {person.windows} direct-action windows, "
        f"log-likelihood {person.log_likelihood:.1f} (best of {person.hypotheses} orders x "
        f"routes, {unique})"
    )


def people_header(fit: PeopleFit, command: str) -> list[str]:
    """Provenance of a population drawn around fitted people."""
    margins = ", ".join(f"{k} {v}" for k, v in MARGIN.items())
    people = f"{len(fit.people)} human participant" + ("s" if len(fit.people) != 1 else "")
    return [
        f"Simulated participants drawn around the {people} of study {fit.study!r}, by "
        f"shared-autonomy {__version__}.",
        f"command: {command}",
        "Each person: maximum likelihood of their ratings, overrides and direct actions under",
        "the SimulatedOperator's model (shared_autonomy.calibration.likelihood); goal changes",
        f"are not modelled. Ranges span the people, widened by {WIDEN:.0%} of the span on each",
        f"side (at least 0.02; {margins}), within the parameters' bounds.",
        "kept at the base population's ranges: " + (", ".join(fit.kept) or "none"),
        *[_person_line(p) for p in fit.people],
        "",
    ]
