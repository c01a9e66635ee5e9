"""The rows an episode writes: its steps, its update, its completion, built for one insert each.

A step row holds every field of a :class:`~shared_autonomy.transitions.Transition` (the
permissible actions as bits, the probabilities as JSON lists, the observations as float32
bytes). On SQLite, the default, the rows go to the driver directly (:func:`insert_steps`).

>>> sorted(update_row(7, {"accepted": True, "epochs": 2, "n_samples": 40, "policy_loss": 0.5,
...     "value_loss": 0.25, "approx_kl": 0.01, "clip_fraction": 0.0, "duration_s": 0.1,
...     "stop_reason": None, "entropy": float("nan")})["stats"].items())[:3]
[('accepted', True), ('approx_kl', 0.01), ('clip_fraction', 0.0)]
>>> import json
>>> json_text([0.25, 0.5]) == json.dumps([0.25, 0.5])
True
>>> json_text([0.25, float("nan")])   # standard JSON, which PostgreSQL accepts
'[0.25, {"__float__": "nan"}]'
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from operator import itemgetter
from typing import Any

import numpy as np
from sqlalchemy import Connection, bindparam, insert, update

from shared_autonomy import json_values
from shared_autonomy.session.timing import PromptTime
from shared_autonomy.store import schema
from shared_autonomy.transitions import Transition

FINISH_EPISODE = update(schema.Episode).where(schema.Episode.id == bindparam("episode_key"))
"""Sets the columns its parameters name on episode ``episode_key`` (compiled once)."""

STEP_COLUMNS = tuple(c.name for c in schema.Step.__table__.columns if not c.primary_key)


def insert_steps(
    connection: Connection,
    episode_id: int,
    transitions: Sequence[Transition],
    timings: Sequence[PromptTime | None] | None = None,
) -> None:
    """Insert the rows of ``transitions``. SQLite's driver takes the values as they are (the
    JSON columns as their text), so they go to it directly: SQLAlchemy's processing of every
    parameter of every row cost three times the insert itself (issue 17). Other databases get
    SQLAlchemy's insert; the rows are the same. ``timings`` (one per transition) are the
    prompts' times of a real participant; without them those columns stay empty."""
    times = list(timings) if timings is not None else [None] * len(transitions)
    if len(times) != len(transitions):
        raise ValueError(f"{len(times)} prompt times for {len(transitions)} step records")
    if connection.dialect.name != "sqlite":
        rows = [step_row(episode_id, t, timing=k) for t, k in zip(transitions, times, strict=True)]
        connection.execute(insert(schema.Step), rows)
        return
    quote = connection.dialect.identifier_preparer.quote
    names = ", ".join(map(quote, STEP_COLUMNS))
    places = ", ".join("?" * len(STEP_COLUMNS))
    sql = f"INSERT INTO {quote(schema.Step.__tablename__)} ({names}) VALUES ({places})"
    values = itemgetter(*STEP_COLUMNS)
    connection.exec_driver_sql(
        sql,
        [
            values(step_row(episode_id, t, json_text, k))
            for t, k in zip(transitions, times, strict=True)
        ],
    )


def json_text(value: Any) -> str:
    """What SQLAlchemy stores in a JSON column (:func:`.json_values.dumps`), sooner for
    ``None`` and for a list of finite floats: JSON writes each as its ``repr``."""
    if value is None:
        return "null"
    if type(value) is list and all(type(v) is float and math.isfinite(v) for v in value):
        return f"[{', '.join(map(float.__repr__, value))}]"
    return json_values.dumps(value)


def _as_is(value: Any) -> Any:
    return value


def step_row(
    episode_id: int,
    t: Transition,
    json_column: Callable[[Any], Any] = _as_is,
    timing: PromptTime | None = None,
) -> dict[str, Any]:
    """The step row of ``t`` (with its prompt's ``timing``, if measured); ``json_column``
    makes a JSON column's value what is bound (SQLAlchemy takes the value, a bare driver its
    text)."""
    mask_bits = sum(1 << a for a, ok in enumerate(np.asarray(t.mask).tolist()) if ok)
    return {
        "episode_id": episode_id,
        "step": t.step,
        "source": t.source.value,
        "proposed_by": None if t.proposed_by is None else t.proposed_by.value,
        "cell_r": t.cell[0],
        "cell_theta": t.cell[1],
        "action": t.action,
        "behaviour_prob": float(t.behaviour_prob),
        "r1": float(t.r1),
        "r2": float(t.r2),
        "r3": float(t.r3),
        "r4": float(t.r4),
        "reward": float(t.reward),
        "override": bool(t.override),
        "rating": int(t.rating),
        "direct_action": t.direct_action,
        "goal_r": None if t.goal is None else int(t.goal[0]),
        "goal_theta": None if t.goal is None else int(t.goal[1]),
        "terminated": bool(t.terminated),
        "truncated": bool(t.truncated),
        "mask": mask_bits,
        "probs": json_column(_floats(t.probs)),
        "prior": json_column(_floats(t.prior if t.prior is not None else t.probs)),
        "likelihood": json_column(None if t.likelihood is None else _floats(t.likelihood)),
        "obs": np.asarray(t.obs, dtype="<f4").tobytes(),
        "next_obs": np.asarray(t.next_obs, dtype="<f4").tobytes(),
        "shown_wall": None if timing is None else timing.shown_wall,
        "shown_s": None if timing is None else timing.shown_s,
        "decision_s": None if timing is None else timing.decision_s,
        "plan_decision_s": None if timing is None else timing.plan_decision_s,
    }


def _floats(values: Any) -> list[float]:
    return np.asarray(values, dtype=np.float64).tolist()  # type: ignore[no-any-return]


def update_row(episode_id: int, stats: dict[str, Any]) -> dict[str, Any]:
    return {
        "episode_id": episode_id,
        "accepted": bool(stats["accepted"]),
        "epochs": int(stats["epochs"]),
        "n_samples": int(stats["n_samples"]),
        "policy_loss": _finite(stats["policy_loss"]),
        "value_loss": _finite(stats["value_loss"]),
        "approx_kl": _finite(stats["approx_kl"]),
        "clip_fraction": float(stats["clip_fraction"]),
        "duration_s": float(stats["duration_s"]),
        "stats": _jsonable(stats),
    }


def _finite(value: Any) -> float | None:
    """A loss as its column holds it: ``None`` (NULL) for the NaN of a rejected update (SQLite
    would store a NaN as NULL anyway, and PostgreSQL as NaN: both now read back alike)."""
    number = float(value)
    return number if math.isfinite(number) else None


def _jsonable(values: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in values.items():
        if isinstance(value, bool | int | str) or value is None:
            out[key] = value
        elif isinstance(value, float | np.floating):
            out[key] = float(value) if np.isfinite(value) else None
        else:
            out[key] = str(value)
    return out
