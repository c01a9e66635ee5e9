"""Reading a study database as data frames, and exporting it to CSV (and Parquet).

The frames carry the participant, experiment and LH step on every row, so a CSV opens in
any statistics package without joins. ``steps`` spreads the probability vectors into
``probs_0..3``, ``prior_0..3``, ``likelihood_0..3`` and, on SHFT steps, ``posterior_0..3``.
A database written by an earlier version is read without being changed: its columns under
today's names (:func:`~shared_autonomy.store.upgrade.readable_columns`) and, written before
the ``shown`` column (now ``n_shown``), in today's metric definitions
(:func:`with_rates_per_shown`).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path
from typing import Any

import pandas as pd
from sqlalchemy import inspect, select

from shared_autonomy import json_values
from shared_autonomy.errors import ConfigError
from shared_autonomy.files import publish, staging_folder
from shared_autonomy.store import schema
from shared_autonomy.store.database import StudyStore
from shared_autonomy.store.upgrade import readable_columns, stored_columns
from shared_autonomy.transitions import Source

_ACTIONS = range(4)


def _frame(store: StudyStore, query: Any) -> pd.DataFrame:
    with store.engine.connect() as connection:
        return pd.read_sql(query, connection)


def _runs(store: StudyStore) -> pd.DataFrame:
    query = select(
        schema.Run.id.label("run_id"),
        schema.Participant.name.label("participant"),
        schema.Participant.kind.label("participant_kind"),
        schema.Run.experiment,
        schema.Run.position,
        schema.Run.status,
    ).join(schema.Participant, schema.Participant.id == schema.Run.participant_id)
    return _frame(store, query)


def study_frames(store: StudyStore, steps: bool = True) -> dict[str, Any]:
    """Every table of the study as a data frame, plus ``study`` (a dict) for the report.

    ``steps=False`` leaves the per-step records out (``steps`` is then ``None``): what a
    power analysis reads of each replicate. A database written before the ``shown`` column
    needs them for today's metrics, so they are read there anyway.
    """
    runs = _runs(store)
    keys = ["run_id", "participant", "experiment"]
    stored = stored_columns(store.engine, schema.Episode.__tablename__)
    episode_cols = readable_columns(store.engine, schema.Episode, skip={"run_id"})
    episodes = _frame(
        store,
        select(schema.Episode.run_id, *episode_cols).where(schema.Episode.status == "complete"),
    ).rename(columns={"id": "episode_id"})
    episodes = (
        runs[[*keys, "position"]]
        .merge(episodes, on="run_id")
        .sort_values(["participant", "experiment", "lh_step"])
    )
    keyed = episodes[["episode_id", "participant", "experiment", "lh_step"]]

    step_frame = _steps(store, keyed) if steps or "n_shown" not in stored else None
    if "n_shown" not in stored and step_frame is not None:
        episodes = with_rates_per_shown(episodes, step_frame)

    updates = keyed.merge(
        _frame(store, select(schema.Update)).rename(columns={"id": "update_id"}), on="episode_id"
    )
    checkpoints = keyed.merge(
        _frame(store, select(schema.Checkpoint.episode_id, schema.Checkpoint.sha256)),
        on="episode_id",
    )
    questionnaire = runs[keys].merge(
        _frame(store, select(schema.Questionnaire)).drop(columns=["id"]), on="run_id"
    )
    workload = _answers(store, runs[keys], schema.Workload, ["participant", "experiment", "scale"])
    comments = _answers(store, runs[keys], schema.Comment, ["participant", "experiment"])
    participants = _frame(store, select(schema.Participant))
    study_rows = _frame(store, select(schema.Study))
    study = _study(study_rows)
    return {
        "study": study,
        "study_table": study_rows,
        "participants": participants,
        "runs": runs,
        "episodes": episodes.reset_index(drop=True),
        "steps": None if step_frame is None or not steps else step_frame.reset_index(drop=True),
        "updates": updates,
        "checkpoints": checkpoints,
        "questionnaire": questionnaire.sort_values(["participant", "experiment", "item"]),
        "workload": workload,
        "comments": comments,
    }


def _answers(store: StudyStore, runs: pd.DataFrame, model: Any, order: list[str]) -> pd.DataFrame:
    """A real participant's NASA-TLX ratings or comments, keyed like the questionnaire (empty
    for a database written before them)."""
    columns = [c.name for c in model.__table__.columns if c.name != "id"]
    if model.__tablename__ not in inspect(store.engine).get_table_names():
        frame = pd.DataFrame(columns=columns)
    else:
        frame = _frame(store, select(model)).drop(columns=["id"])
    merged = runs.merge(frame, on="run_id")
    return merged.sort_values(order).reset_index(drop=True)


def _steps(store: StudyStore, keyed: pd.DataFrame) -> pd.DataFrame:
    """The steps of the complete episodes ``keyed`` lists, one column per action's value."""
    step_cols = readable_columns(
        store.engine, schema.Step, skip={"obs", "next_obs", "probs", "prior", "likelihood"}
    )
    steps = _frame(
        store,
        select(*step_cols, schema.Step.probs, schema.Step.prior, schema.Step.likelihood),
    ).rename(columns={"id": "step_id"})
    steps = keyed.merge(steps, on="episode_id").sort_values(
        ["participant", "experiment", "lh_step", "step"]
    )
    for name in ("probs", "prior", "likelihood"):
        values = steps.pop(name).map(_as_list)
        for a in _ACTIONS:
            steps[f"{name}_{a}"] = values.map(lambda v, a=a: None if v is None else v[a])
    shft = steps["source"] == "shft"
    for a in _ACTIONS:
        steps[f"posterior_{a}"] = steps[f"probs_{a}"].where(shft)
    steps["direct_action"] = steps["direct_action"].astype("Int64")
    steps["goal_r"] = steps["goal_r"].astype("Int64")
    steps["goal_theta"] = steps["goal_theta"].astype("Int64")
    return steps


def _study(study_rows: pd.DataFrame) -> dict[str, Any]:
    """The study row as the report shows it: its experiments and every setting."""
    if not len(study_rows):
        return {}
    row = study_rows.iloc[0].to_dict()
    experiments = _as_list(row["experiments"]) or []
    settings = _as_dict(row["settings"]) or {}
    return {
        "experiments": list(experiments),
        "settings": {
            "study": row["name"],
            "seed": int(row["seed"]),
            "layout": row["layout"],
            "policy": row["policy"],
            "policy sha256": row["policy_sha256"],
            "participants": int(row["participants"]),
            "episodes per experiment": int(row["episodes"]),
            **settings,
        },
    }


def with_rates_per_shown(episodes: pd.DataFrame, steps: pd.DataFrame) -> pd.DataFrame:
    """Episodes of a database written before the ``shown`` column, in today's definitions.

    Such a database stored satisfaction and the override rate per episode length: those
    values move to ``satisfaction_per_length`` and ``override_rate_per_length``, and
    ``n_shown``, ``satisfaction`` and ``override_rate`` are recomputed from the episode's
    steps. ``episodes`` carries today's column names (:func:`study_frames` reads them so).
    """
    shown = (steps["source"] != Source.HUMAN.value).groupby(steps["episode_id"]).sum()
    out = episodes.assign(
        satisfaction_per_length=episodes["satisfaction"],
        override_rate_per_length=episodes["override_rate"],
        n_shown=episodes["episode_id"].map(shown).fillna(0).astype(int),
    )
    denominator = out["n_shown"].clip(lower=1)
    out["satisfaction"] = out["n_positive"] / denominator
    out["override_rate"] = out["n_overrides"] / denominator
    return out


def read_study_frames(url: str | Path, steps: bool = True) -> dict[str, Any]:
    """The frames of the study database at ``url`` (what ``shared-autonomy analyze`` reads);
    ``steps=False`` leaves the per-step records out (:func:`study_frames`).

    Raises:
        ConfigError: no database at ``url``, or one that holds no study.
    """
    store = StudyStore(url, create=False)
    try:
        return study_frames(store, steps)
    finally:
        store.close()


_FILES = {
    "study_table": "study",
    "participants": "participants",
    "runs": "runs",
    "episodes": "episodes",
    "steps": "steps",
    "updates": "updates",
    "checkpoints": "checkpoints",
    "questionnaire": "questionnaire",
    "workload": "workload",
    "comments": "comments",
}


def export_study(url: str | Path, out_dir: str | Path) -> list[Path]:
    """Write one CSV per table (and Parquet where pyarrow is installed) and ``study.json``.

    The files are written into a staging folder inside ``out_dir`` and moved into place only
    once all are complete: an interrupted export leaves an earlier export's files as they
    were, never some new and some old or cut short (which ``analyze`` would read as one). An
    earlier export's file this one does not write (its Parquet, pyarrow since removed) is
    removed; no other file of ``out_dir`` is touched.
    """
    out = Path(out_dir)
    if out.exists() and not out.is_dir():  # before reading the database
        raise ConfigError(f"--out {str(out)!r} is a file, not a folder: give a folder to write")
    frames = read_study_frames(url)
    with staging_folder(out, ".export-partial-") as staging:
        names = _write_export(frames, staging)
        publish(staging, out, names, EXPORT_NAMES)  # and an earlier export's other files go
    return [out / name for name in names]


EXPORT_NAMES = frozenset(
    {"study.json"} | {f"{stem}.{kind}" for stem in _FILES.values() for kind in ("csv", "parquet")}
)
"""Every file an export may write."""


def _write_export(frames: dict[str, Any], folder: Path) -> list[str]:
    """The export's files, written into ``folder``; their names."""
    parquet = importlib.util.find_spec("pyarrow") is not None
    written = []
    for key, stem in _FILES.items():
        frame: pd.DataFrame = frames[key]
        for column in frame.columns:
            if frame[column].map(lambda v: isinstance(v, dict | list)).any():
                frame = frame.assign(**{column: frame[column].map(json_values.dumps)})
        frame.to_csv(folder / f"{stem}.csv", index=False)
        written.append(f"{stem}.csv")
        if parquet:
            frame.to_parquet(folder / f"{stem}.parquet", index=False)
            written.append(f"{stem}.parquet")
    text = json_values.dumps(frames["study"], indent=2, default=str)  # no bare Infinity
    (folder / "study.json").write_text(text, encoding="utf-8")
    written.append("study.json")
    return written


def _as_list(value: Any) -> list[Any] | None:
    if value is None or (isinstance(value, float) and pd.isna(value)):
        return None
    if isinstance(value, str):
        loaded = json_values.loads(value)
        return None if loaded is None else list(loaded)
    return list(value)


def _as_dict(value: Any) -> dict[str, Any] | None:
    if value is None:
        return None
    if isinstance(value, str):
        loaded = json_values.loads(value)
        return dict(loaded) if isinstance(loaded, dict) else None
    return dict(value)
