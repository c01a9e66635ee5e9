"""What the analysis reads from one study: :class:`StudyData`, its columns and their checks.

:meth:`StudyData.from_frames` is the one place where frames are validated (required columns,
numeric values, one episode per cell) and normalised; :func:`~.load.load_study` builds it
from files or a database.

>>> import pandas as pd
>>> episodes = pd.DataFrame({
...     "participant": ["P1", "P1"], "experiment": ["EXP-2", "EXP-10"], "lh_step": [1, 1],
...     "satisfaction": [0.5, 0.7], "override_rate": [0.1, 0.0], "task_return": [0.05, 0.09],
...     "episode_length": [14, 12]})
>>> data = StudyData.from_frames(episodes)
>>> data.experiments, data.reference, data.participants
(('EXP-2', 'EXP-10'), 'EXP-10', ('P1',))

Frames written before issue 16's vocabulary (an older export folder) carry other headers;
they are read under today's names (:data:`OLD_HEADERS`):

>>> old = episodes.rename(columns={"override_rate": "overrides"})
>>> StudyData.from_frames(old).episodes["override_rate"].tolist()
[0.1, 0.0]
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from shared_autonomy.analysis.metrics import METRICS, PER_LENGTH_METRICS
from shared_autonomy.analysis.reference import LIKERT_SCALE
from shared_autonomy.errors import ConfigError
from shared_autonomy.vocabulary import EPISODE_RENAMES, STEP_RENAMES

EPISODE_COLUMNS: tuple[str, ...] = ("participant", "experiment", "lh_step", *METRICS)
"""Required columns of the episode metrics (``success`` and :data:`PER_LENGTH_METRICS` are
optional)."""

QUESTIONNAIRE_COLUMNS: tuple[str, ...] = ("participant", "experiment", "item", "score")
"""Required columns of the questionnaire answers (``synthetic`` is optional)."""

ACTIONS = 4
"""Number of discrete actions (L, R, F, B) in the prior/likelihood/posterior columns."""

STEP_COLUMNS: tuple[str, ...] = ("participant", "experiment", "lh_step", "step", "source", "action")
"""Required columns of the step records; SHFT steps add ``prior_0..3``, ``likelihood_0..3``,
``posterior_0..3``, ``goal_r`` and ``goal_theta``."""

OLD_HEADERS: dict[str, dict[str, str]] = {"episodes": EPISODE_RENAMES, "steps": STEP_RENAMES}
"""Per frame, the headers exports written before issue 16's vocabulary carry: old name →
today's (the study database's own renames are in ``shared_autonomy.store.upgrade``). A
column is renamed only where the frame lacks today's name."""

SHFT_COLUMNS: tuple[str, ...] = tuple(
    f"{kind}_{a}" for kind in ("prior", "likelihood", "posterior") for a in range(ACTIONS)
)
"""The probability columns a SHFT step carries (Figure 9)."""


def natural_key(text: str) -> tuple[object, ...]:
    """Sort key that orders ``EXP-2`` before ``EXP-10``.

    >>> sorted(["EXP-10", "EXP-2", "EXP-1"], key=natural_key)
    ['EXP-1', 'EXP-2', 'EXP-10']
    """
    return tuple(
        (0, int(part), "") if part.isdigit() else (1, 0, part)
        for part in re.split(r"(\d+)", text)
        if part
    )


@dataclass(frozen=True)
class StudyData:
    """Everything the analysis reads from one study, as validated DataFrames.

    Build it with :meth:`from_frames` (which checks columns and types) or :func:`load_study`.
    """

    episodes: pd.DataFrame
    """One row per episode: :data:`EPISODE_COLUMNS`, optionally ``success``."""
    questionnaire: pd.DataFrame
    """One row per answer: :data:`QUESTIONNAIRE_COLUMNS`, optionally ``synthetic`` (may be
    empty)."""
    steps: pd.DataFrame | None
    """Per-step records (:data:`STEP_COLUMNS` and, for SHFT steps, :data:`SHFT_COLUMNS`), or
    None when the source has none."""
    settings: Mapping[str, object]
    """Study settings shown in the report as they are."""
    experiments: tuple[str, ...]
    """Experiment order (the within-subject factor's levels), e.g. ``EXP-1`` … ``EXP-5``."""
    reference: str
    """The experiment compared with every other (the paper's EXP-5: LHFT + SHFT)."""
    descriptions: Mapping[str, str] = field(default_factory=dict)
    """Optional one-line description per experiment."""
    source: str = ""
    """Where the data came from (shown in the report)."""
    workload: pd.DataFrame | None = None
    """Real participants' NASA-TLX ratings (``participant, experiment, scale, score``), or None."""
    comments: pd.DataFrame | None = None
    """Real participants' comments (``participant, experiment, text``), or None."""

    @property
    def participants(self) -> tuple[str, ...]:
        """Participant ids in natural order."""
        ids = {str(p) for p in self.episodes["participant"].unique()}
        ids.update(str(p) for p in self.questionnaire["participant"].unique())
        return tuple(sorted(ids, key=natural_key))

    @property
    def metrics(self) -> tuple[str, ...]:
        """:data:`METRICS`, then those of :data:`PER_LENGTH_METRICS` the episodes carry."""
        extra = [m for m in PER_LENGTH_METRICS if m in self.episodes.columns]
        return (*METRICS, *extra)

    @property
    def lh_steps(self) -> tuple[int, ...]:
        """The LH steps present in the episodes, ascending."""
        return tuple(sorted({int(s) for s in self.episodes["lh_step"].unique()}))

    @classmethod
    def from_frames(
        cls,
        episodes: pd.DataFrame,
        questionnaire: pd.DataFrame | None = None,
        steps: pd.DataFrame | None = None,
        settings: Mapping[str, object] | None = None,
        experiments: Sequence[str] | None = None,
        reference: str | None = None,
        descriptions: Mapping[str, str] | None = None,
        source: str = "",
        workload: pd.DataFrame | None = None,
        comments: pd.DataFrame | None = None,
    ) -> StudyData:
        """Validate and normalise the frames (copies them) into a :class:`StudyData`."""
        episodes = _normalise_episodes(episodes, source)
        questionnaire = normalise_questionnaire(questionnaire, source)
        steps = _normalise_steps(steps, source)
        seen = set(episodes["experiment"]) | set(questionnaire["experiment"])
        if experiments:
            order = tuple(str(e) for e in experiments)
            twice = next((e for e in order if order.count(e) > 1), None)
            if twice is not None:
                raise ConfigError(
                    f"experiment {twice!r} is listed twice in the experiment order "
                    f"{list(order)} of {source or 'the study'}: list each once"
                )
            unknown = sorted(seen - set(order), key=natural_key)
            if unknown:
                raise ConfigError(
                    f"experiments {unknown} appear in the data of {source or 'the study'} but "
                    f"not in its experiment order {list(order)} (an export's study.json "
                    "'experiments', else the experiments the episode metrics hold): add their "
                    "episodes (or list them in study.json), or remove their rows"
                )
        else:
            order = tuple(sorted(seen, key=natural_key))
        if not order or episodes.empty:
            raise ConfigError(f"episodes of {source or 'the study'} are empty: nothing to analyse")
        ref = default_reference(order) if reference is None else str(reference)
        if ref not in order:
            raise ConfigError(
                f"reference experiment {ref!r} is not one of {list(order)}: pick one of them"
            )
        return cls(
            episodes=episodes,
            questionnaire=questionnaire,
            steps=steps,
            settings=dict(settings or {}),
            experiments=order,
            reference=ref,
            descriptions=dict(descriptions or {}),
            source=source,
            workload=_keyed(workload, ("participant", "experiment", "scale", "score"), source),
            comments=_keyed(comments, ("participant", "experiment", "text"), source),
        )

    def with_reference(self, reference: str) -> StudyData:
        """The same data with another reference experiment (checked)."""
        return StudyData.from_frames(
            self.episodes,
            self.questionnaire,
            self.steps,
            self.settings,
            self.experiments,
            reference,
            self.descriptions,
            self.source,
            self.workload,
            self.comments,
        )


def _require(frame: pd.DataFrame, columns: Sequence[str], what: str, source: str) -> None:
    missing = [c for c in columns if c not in frame.columns]
    if missing:
        raise ConfigError(
            f"{what} of {source or 'the study'} lack the column(s) {missing} (have "
            f"{list(frame.columns)}): the required columns are {', '.join(columns)}"
        )


def _numeric(frame: pd.DataFrame, column: str, what: str, source: str) -> pd.Series:
    values = pd.to_numeric(frame[column], errors="coerce")
    bad = frame[column][values.isna() & frame[column].notna()]
    if len(bad):
        raise ConfigError(
            f"{what} of {source or 'the study'}: column {column!r} must be numeric, got "
            f"{bad.iloc[0]!r} in row {bad.index[0]}; fix or remove that row"
        )
    return values


def with_current_headers(frame: pd.DataFrame, kind: str) -> pd.DataFrame:
    """``frame`` with the old headers of ``kind`` (``episodes``, ``steps``) renamed to
    today's, where today's is not there already (a copy; unchanged when none is old)."""
    renamed = {
        old: new
        for old, new in OLD_HEADERS[kind].items()
        if old in frame.columns and new not in frame.columns
    }
    return frame.rename(columns=renamed) if renamed else frame.copy()


def _as_names(out: pd.DataFrame, columns: Sequence[str], what: str, source: str) -> None:
    """Columns of names as text, in place; an empty cell is refused, naming its row (as text
    it became ``nan``: a participant of that name, or a crash sorting the experiments)."""
    for column in columns:
        values = out[column]
        blank = values.isna() | (values.astype(str).str.strip() == "")
        if blank.any():
            raise ConfigError(
                f"{what} of {source or 'the study'}: {column} is empty in row "
                f"{blank.idxmax()}: fill it in or remove the row"
            )
        out[column] = values.astype(str)


def _normalise_episodes(frame: pd.DataFrame, source: str) -> pd.DataFrame:
    out = with_current_headers(frame, "episodes")
    _require(out, EPISODE_COLUMNS, "episode metrics", source)
    _as_names(out, ("participant", "experiment"), "episode metrics", source)
    steps = _numeric(out, "lh_step", "episode metrics", source)
    if steps.isna().any() or not np.isfinite(steps).all() or (steps != steps.round()).any():
        raise ConfigError(
            f"episode metrics of {source or 'the study'}: every lh_step must be an integer "
            "(0 is the warm-up episode); fix the empty, infinite or fractional values"
        )
    if (steps < 0).any():
        raise ConfigError(
            f"episode metrics of {source or 'the study'}: lh_step = {int(steps.min())} in row "
            f"{steps.idxmin()}: LH steps count from 0 (the warm-up episode)"
        )
    out["lh_step"] = steps.astype(int)
    for metric in (*METRICS, *(m for m in PER_LENGTH_METRICS if m in out.columns)):
        values = _numeric(out, metric, "episode metrics", source).astype(float)
        infinite = values[np.isinf(values)]
        if len(infinite):
            raise ConfigError(
                f"episode metrics of {source or 'the study'}: {metric} = {infinite.iloc[0]} in "
                f"row {infinite.index[0]}: give a finite number, or leave the cell empty"
            )
        out[metric] = values
    if "success" in out.columns:
        out["success"] = out["success"].map(_as_bool)
    keys = ["participant", "experiment", "lh_step"]
    duplicated = out[out.duplicated(keys, keep=False)]
    if len(duplicated):
        row = duplicated.iloc[0]
        raise ConfigError(
            f"episode metrics of {source or 'the study'} have {len(duplicated)} rows for the same "
            f"(participant, experiment, lh_step), e.g. ({row['participant']}, "
            f"{row['experiment']}, {row['lh_step']}): keep one episode per cell"
        )
    return out.reset_index(drop=True)


def _as_bool(value: object) -> bool:
    if isinstance(value, str):
        return value.strip().lower() in {"1", "true", "yes", "t", "y"}
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return False
    return bool(value)


def normalise_questionnaire(frame: pd.DataFrame | None, source: str) -> pd.DataFrame:
    """Checked and normalised questionnaire answers (an empty frame for None)."""
    if frame is None:
        return pd.DataFrame({c: pd.Series(dtype=object) for c in QUESTIONNAIRE_COLUMNS})
    _require(frame, QUESTIONNAIRE_COLUMNS, "questionnaire answers", source)
    out = frame.copy()
    _as_names(out, ("participant", "experiment", "item"), "questionnaire answers", source)
    out["score"] = _numeric(out, "score", "questionnaire answers", source).astype(float)
    low, high = LIKERT_SCALE
    outside = out["score"][out["score"].notna() & ~out["score"].between(low, high)]
    if len(outside):
        raise ConfigError(
            f"questionnaire answers of {source or 'the study'}: score {outside.iloc[0]:g} in row "
            f"{outside.index[0]} is outside the {low}..{high} Likert scale of Table 3; fix or "
            "remove that row"
        )
    if "synthetic" in out.columns:
        out["synthetic"] = out["synthetic"].map(_as_bool)
    keys = ["participant", "experiment", "item"]
    duplicated = out[out.duplicated(keys, keep=False)]
    if len(duplicated):  # averaged, they moved Cronbach's α unsaid
        row = duplicated.iloc[0]
        raise ConfigError(
            f"questionnaire answers of {source or 'the study'} have {len(duplicated)} rows for "
            f"the same (participant, experiment, item), e.g. ({row['participant']}, "
            f"{row['experiment']}, {row['item']}): keep one answer per item"
        )
    return out.reset_index(drop=True)


def _normalise_steps(frame: pd.DataFrame | None, source: str) -> pd.DataFrame | None:
    if frame is None:
        return None
    out = with_current_headers(frame, "steps")
    _require(out, STEP_COLUMNS, "step records", source)
    _as_names(out, ("participant", "experiment"), "step records", source)
    out["source"] = out["source"].astype(str).str.strip().str.lower().str.replace("-", "_")
    return out.reset_index(drop=True)


def _keyed(
    frame: pd.DataFrame | None, columns: tuple[str, ...], source: str
) -> pd.DataFrame | None:
    """An optional frame of answers with its ``columns``, participant and experiment as text."""
    if frame is None or frame.empty:
        return None
    _require(frame, columns, "answers", source)
    out = frame[list(columns)].copy()
    out["participant"] = out["participant"].astype(str)
    out["experiment"] = out["experiment"].astype(str)
    if "text" in out.columns:  # an empty comment reads back from a CSV as NaN
        out["text"] = out["text"].fillna("").astype(str)
    return out.reset_index(drop=True)


def in_study_order(found: Iterable[str], order: Sequence[str]) -> list[str]:
    """The experiments ``found`` (each once), those of ``order`` first in its order.

    >>> in_study_order(["EXP-5", "x", "EXP-1", "EXP-5"], ["EXP-1", "EXP-5"])
    ['EXP-1', 'EXP-5', 'x']
    """
    names = list(dict.fromkeys(found))
    return [e for e in order if e in names] + [e for e in names if e not in order]


def default_reference(order: Sequence[str]) -> str:
    """The experiment every other is compared with by default: the last of the paper's own
    (a name without an arbitration suffix such as ``:blend``), else the last one.

    >>> default_reference(["EXP-1", "EXP-5"]), default_reference(["EXP-5", "EXP-5:blend"])
    ('EXP-5', 'EXP-5')
    """
    plain = [e for e in order if ":" not in e]
    return plain[-1] if plain else order[-1]
