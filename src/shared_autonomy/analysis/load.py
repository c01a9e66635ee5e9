"""The one loading boundary of the analysis: any study source becomes a :class:`StudyData`.

Sources :func:`load_study` understands:

- a CSV of episode metrics, one row per episode, with the columns of :data:`EPISODE_COLUMNS`
  (``success`` and the per-length rates :data:`PER_LENGTH_METRICS` optional), plus an optional
  questionnaire CSV (:data:`QUESTIONNAIRE_COLUMNS`);
- a directory as ``shared-autonomy export`` writes it: ``episodes.csv`` (required),
  ``questionnaire.csv``, ``steps.csv`` (:data:`STEP_COLUMNS`) and ``study.json``;
- a study database (a path ending ``.sqlite``/``.sqlite3``/``.db``, or a URL with ``://``),
  read through ``shared_autonomy.store.read_study_frames(url)``, which returns the same frames
  as the CSVs under the keys ``episodes``, ``questionnaire``, ``steps`` and optionally
  ``study`` (the ``study.json`` content as a dict).

``study.json`` is an object with optional keys ``experiments`` (the order: a list of names,
or of objects ``{"name": ..., "description": ...}``), ``reference`` (the experiment every
other is compared with; default the last one) and ``settings`` (shown in the report as they
are; without it, every other top-level key is taken as a setting).

The study's columns and :class:`~.data.StudyData` itself live in :mod:`~.data` (and
:mod:`~.metrics`); they stay importable from here.

>>> DATABASE_SUFFIXES
('.sqlite', '.sqlite3', '.db')
"""

from __future__ import annotations

import importlib
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import pandas as pd

from shared_autonomy import json_values
from shared_autonomy.analysis.data import (
    ACTIONS,
    EPISODE_COLUMNS,
    QUESTIONNAIRE_COLUMNS,
    SHFT_COLUMNS,
    STEP_COLUMNS,
    StudyData,
    natural_key,
    normalise_questionnaire,
)
from shared_autonomy.analysis.metrics import METRICS, PER_LENGTH_METRICS
from shared_autonomy.errors import ConfigError
from shared_autonomy.vocabulary import PRACTICE

__all__ = [
    "ACTIONS",
    "DATABASE_SUFFIXES",
    "EPISODE_COLUMNS",
    "KINDS",
    "METRICS",
    "PER_LENGTH_METRICS",
    "QUESTIONNAIRE_COLUMNS",
    "SHFT_COLUMNS",
    "STEP_COLUMNS",
    "StudyData",
    "load_study",
    "natural_key",
    "study_from_frames",
]

DATABASE_SUFFIXES = (".sqlite", ".sqlite3", ".db")
KINDS = ("human", "simulated")
"""The participants' kinds a study records (``participant.kind``), which ``kind`` selects."""


def load_study(
    input: str | Path, questionnaire_csv: str | Path | None = None, kind: str | None = None
) -> StudyData:
    """Load a study from a CSV of episode metrics, an export directory or a study database.

    ``questionnaire_csv``, when given, replaces the source's questionnaire answers. ``kind``
    (one of :data:`KINDS`) keeps only the participants of that kind — the real people
    (``human``, recorded through the console) or the simulated ones — in every frame; the
    study's settings then say which (``participants analysed``). It needs to know each
    participant's kind: a database, an export directory (its ``participants.csv``) or an
    episode CSV with a ``participant_kind`` column.
    Raises :class:`~shared_autonomy.errors.ConfigError` naming the input and the fix.
    """
    text = str(input)
    if kind is not None and kind not in KINDS:
        raise ConfigError(f"--kind {kind!r} is not one of {', '.join(KINDS)}: pick one")
    if "://" in text or text.lower().endswith(DATABASE_SUFFIXES):
        data = _from_database(text, kind)
    else:
        path = Path(text)
        if path.is_dir():
            data = _from_directory(path, kind)
        elif path.is_file() and path.suffix.lower() == ".csv":
            frames = {"episodes": _read_csv(path)}
            if kind is not None:
                frames = _of_kind(frames, _kinds_in_column(frames["episodes"], text), kind, text)
            data = study_from_frames(frames, str(path))
        elif not path.exists():
            raise ConfigError(
                f"INPUT {text!r} does not exist: give a CSV of episode metrics, a directory "
                "written by `shared-autonomy export`, or a study database path or URL"
            )
        else:
            raise ConfigError(
                f"INPUT {text!r} is neither a .csv file, an export directory nor a study "
                f"database ({', '.join(DATABASE_SUFFIXES)} or a URL)"
            )
    if questionnaire_csv is not None:
        # Checked against its own file name first, so that an error names the CSV.
        answers = normalise_questionnaire(
            _read_csv(Path(questionnaire_csv)), str(questionnaire_csv)
        )
        if kind is not None:  # the answers of the participants of that kind
            answers = answers[answers["participant"].isin(set(data.episodes["participant"]))]
        data = StudyData.from_frames(
            data.episodes,
            answers,
            data.steps,
            data.settings,
            data.experiments,
            data.reference,
            data.descriptions,
            data.source,
            data.workload,
            data.comments,
        )
    return data


def _read_csv(path: Path) -> pd.DataFrame:
    if not path.is_file():
        raise ConfigError(f"CSV file {str(path)!r} does not exist: check the path")
    try:
        return pd.read_csv(path)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as error:
        raise ConfigError(f"CSV file {str(path)!r} cannot be read ({error}): fix it") from None


def _kinds_in_column(episodes: pd.DataFrame, source: str) -> dict[str, str]:
    if "participant_kind" not in episodes.columns:
        raise ConfigError(
            f"--kind needs each participant's kind, and the episode CSV {source!r} has no "
            "'participant_kind' column: add one (human or simulated), or pass the study "
            "database or the directory `shared-autonomy export` wrote"
        )
    return _kind_of_each(episodes["participant"], episodes["participant_kind"])


def _kinds_of(participants: Any, source: str) -> dict[str, str]:
    """Each participant's kind from a ``participants`` frame (the database's table)."""
    if not isinstance(participants, pd.DataFrame) or not {"name", "kind"} <= set(
        participants.columns
    ):
        raise ConfigError(
            f"--kind needs each participant's kind, and {source!r} does not list the "
            "participants (participants.csv with columns name and kind): export the study "
            "again with `shared-autonomy export`, or analyse the database itself"
        )
    return _kind_of_each(participants["name"], participants["kind"])


def _kind_of_each(names: pd.Series, kinds: pd.Series) -> dict[str, str]:
    """Participant name → kind, from two aligned columns (a name may repeat)."""
    return {str(n): str(k) for n, k in zip(names, kinds, strict=True)}


def _of_kind(
    frames: Mapping[str, Any], kinds: Mapping[str, str], kind: str, source: str
) -> dict[str, Any]:
    """``frames`` with only the rows of the participants of ``kind``, and the study's
    settings saying so."""
    keep = {name for name, k in kinds.items() if k == kind}
    if not keep:
        present = sorted(set(kinds.values())) or ["none"]
        raise ConfigError(
            f"--kind {kind}: {source!r} has no {kind} participant (its participants' kinds: "
            f"{', '.join(present)}): pick another --kind, or leave it out to analyse everyone"
        )
    out = dict(frames)
    for name in ("episodes", "steps", "questionnaire", "workload", "comments"):
        frame = out.get(name)
        if isinstance(frame, pd.DataFrame) and "participant" in frame.columns:
            out[name] = frame[frame["participant"].astype(str).isin(keep)]
    study = dict(out.get("study") or {})
    settings = study.get("settings")
    if settings is None:  # every other top-level key is a setting (study_from_frames)
        settings = {k: v for k, v in study.items() if k not in {"experiments", "reference"}}
    analysed = "real people (human)" if kind == "human" else "simulated"
    n_out = len(set(kinds) - keep)
    study["settings"] = {
        **settings,
        "participants analysed": f"{analysed} only: {len(keep)}, {n_out} left out",
    }
    out["study"] = study
    return out


def _from_directory(path: Path, kind: str | None = None) -> StudyData:
    episodes = path / "episodes.csv"
    if not episodes.is_file():
        raise ConfigError(
            f"directory {str(path)!r} has no episodes.csv: point INPUT at a directory written "
            "by `shared-autonomy export`, or at the episode CSV itself"
        )
    frames: dict[str, Any] = {"episodes": _read_csv(episodes)}
    for name in ("questionnaire", "steps", "workload", "comments"):
        if (path / f"{name}.csv").is_file():
            frames[name] = _read_csv(path / f"{name}.csv")
    study = path / "study.json"
    if study.is_file():
        try:
            frames["study"] = json_values.loads(study.read_text(encoding="utf-8"))
        except json.JSONDecodeError as error:
            raise ConfigError(f"{str(study)!r} is not valid JSON ({error}): fix it") from None
    if kind is not None:
        listed = path / "participants.csv"
        participants = _read_csv(listed) if listed.is_file() else None
        frames = _of_kind(frames, _kinds_of(participants, str(path)), kind, str(path))
    return study_from_frames(frames, str(path))


def _from_database(url: str, kind: str | None = None) -> StudyData:
    """Read a study database through ``shared_autonomy.store.read_study_frames(url)``."""
    if "://" not in url and not Path(url).is_file():
        # Opening a missing SQLite file would create an empty database instead of failing.
        raise ConfigError(
            f"INPUT {url!r} does not exist: give the path of an existing study database, "
            "or a database URL such as postgresql://host/study"
        )
    try:
        store = importlib.import_module("shared_autonomy.store")
    except ModuleNotFoundError as error:
        if error.name not in {"shared_autonomy.store"}:
            raise
        store = None
    reader = getattr(store, "read_study_frames", None)
    if reader is None:
        raise ConfigError(
            f"INPUT {url!r} is a study database, and reading one needs "
            "`shared_autonomy.store.read_study_frames`, which this installation does not have: "
            "export the study to CSV files and pass the CSV (or the export directory) instead"
        )
    frames = reader(url)
    if not isinstance(frames, Mapping) or "episodes" not in frames:
        raise ConfigError(
            f"shared_autonomy.store.read_study_frames({url!r}) returned no 'episodes' frame"
        )
    if kind is not None:
        frames = _of_kind(frames, _kinds_of(frames.get("participants"), url), kind, url)
    return study_from_frames(frames, url)


def without_practice(frames: Mapping[str, Any]) -> dict[str, Any]:
    """The frames without the rows of practice blocks (run ``practice``): recorded, not
    analysed."""
    out = dict(frames)
    for name in ("episodes", "steps", "questionnaire", "workload", "comments"):
        frame = out.get(name)
        if isinstance(frame, pd.DataFrame) and "experiment" in frame.columns:
            out[name] = frame[frame["experiment"].astype(str) != PRACTICE]
    return out


def study_from_frames(frames: Mapping[str, Any], source: str) -> StudyData:
    """The :class:`StudyData` of the frames ``read_study_frames`` returns (``study`` describes
    the experiments and settings); practice blocks are left out."""
    frames = without_practice(frames)
    study = frames.get("study") or {}
    if not isinstance(study, Mapping):
        raise ConfigError(f"study description of {source!r} must be a JSON object")
    where = f"the study description of {source!r}"
    listed = study.get("experiments") or []
    if not isinstance(listed, list):
        raise ConfigError(
            f"'experiments' in {where} is {listed!r}: give a list of names or of objects with "
            'a "name", e.g. ["EXP-1", "EXP-5"]'
        )
    settings = study.get("settings")
    if settings is not None and not isinstance(settings, Mapping):
        raise ConfigError(f"'settings' in {where} is {settings!r}: give a JSON object or omit it")
    reference = study.get("reference")
    if reference is not None and not isinstance(reference, str):
        raise ConfigError(
            f"'reference' in {where} is {reference!r}: give an experiment's name, e.g. \"EXP-5\""
        )
    experiments: list[str] = []
    descriptions: dict[str, str] = {}
    for entry in listed:
        if not isinstance(entry, str | Mapping):
            raise ConfigError(
                f"experiment {entry!r} in {where} is neither a name nor an object with a 'name'"
            )
        if isinstance(entry, Mapping):
            if "name" not in entry:
                raise ConfigError(
                    f"experiment {dict(entry)} in the study description of {source!r} has no "
                    "'name': give each experiment a name"
                )
            name = str(entry["name"])
            if entry.get("description"):
                descriptions[name] = str(entry["description"])
        else:
            name = str(entry)
        experiments.append(name)
    if settings is None:
        settings = {k: v for k, v in study.items() if k not in {"experiments", "reference"}}
    return StudyData.from_frames(
        frames["episodes"],
        frames.get("questionnaire"),
        frames.get("steps"),
        settings,
        experiments or None,
        None if reference is None else str(reference),
        descriptions,
        source,
        frames.get("workload"),
        frames.get("comments"),
    )
