"""The per-episode writes of issue 17: faster, and the same rows as before.

A simulated episode is written whole (:meth:`StudyStore.finish_episode`), on SQLite straight
to the driver (:func:`~shared_autonomy.store.rows.insert_steps`); begun ``deferred``, even its
``episode`` row waits for that one transaction. Each of these must store what SQLAlchemy's
insert and the step-by-step path store, value for value and type for type.
"""

from __future__ import annotations

import json
import math
import sqlite3
from contextlib import closing
from pathlib import Path

import numpy as np
import pytest
from sqlalchemy import insert

from shared_autonomy import json_values
from shared_autonomy.buffer import SharedRolloutBuffer
from shared_autonomy.policy import Policy
from shared_autonomy.sppo import SharedPPO
from shared_autonomy.store import EpisodeMetrics, StudyRecord, StudyStore, schema
from shared_autonomy.store.checkpoint import RunState
from shared_autonomy.store.rows import json_text, step_row
from shared_autonomy.transitions import Source, Transition

TIMES = {"started_at", "finished_at", "created_at"}
"""Columns that hold the wall clock, left out of the comparisons."""


def _transition(step: int, **extra: object) -> Transition:
    rng = np.random.default_rng(step)
    obs = rng.random(47).astype(np.float32)
    values: dict[str, object] = {
        "obs": obs,
        "mask": np.array([True, step % 2 == 0, False, True]),
        "probs": rng.dirichlet(np.ones(4)),
        "action": step % 4,
        "source": Source.AUTONOMY,
        "behaviour_prob": 0.25 + step / 1e9,
        "r1": 0.1 * step,
        "r2": -1.0,
        "r3": 0.0,
        "r4": 0.0,
        "reward": 0.1 * step - 4.0,
        "next_obs": obs + np.float32(0.5),
        "terminated": False,
        "truncated": step == 5,
        "step": step,
        "cell": (1, step - 2),
    }
    return Transition(**(values | extra))  # type: ignore[arg-type]


STEPS = [
    _transition(0, direct_action=2, source=Source.HUMAN, behaviour_prob=1.0),
    _transition(1, source=Source.OVERRIDDEN, proposed_by=Source.SHFT, override=True, rating=-1),
    _transition(
        2,
        source=Source.SHFT,
        goal=(2, 3),
        prior=np.full(4, 0.25),
        likelihood=np.array([0.1, 0.2, 0.3, 0.4]),
        rating=1,
    ),
    _transition(3, probs=np.array([0.0, float("nan"), 1.0, float("inf")])),
    _transition(4, probs=np.array([1e-300, 0.1 + 0.2, 1 / 3, 5e-324])),
    _transition(5, source=Source.NEXT_BEST),
]
METRICS = EpisodeMetrics(
    True, False, 6, 5, 1, 1, 1, 1, 5, 0.2, 0.2, 1 / 6, 1 / 6, 1.5, 0.25
)  # fmt: skip
STATS = {
    "accepted": True, "epochs": 2, "n_samples": 6, "policy_loss": -0.5, "value_loss": 0.25,
    "approx_kl": 0.01, "clip_fraction": 0.0, "duration_s": 0.1, "entropy": float("nan"),
    "stop_reason": "target_kl",
}  # fmt: skip


def _store(path: Path) -> tuple[StudyStore, int]:
    store = StudyStore(path)
    record = StudyRecord("demo", 0, "paper", "base", "ab" * 32, ["EXP-1"], 1, 2, {})
    study = store.open_study(record)
    participant = store.participant(study, "P01", "simulated", 0, {})
    return store, store.run(study, participant, "EXP-1", 0)


def _rows(path: Path) -> dict[str, list[tuple[object, ...]]]:
    """Every table's rows, each value with its SQLite storage class, without timestamps."""
    out = {}
    with closing(sqlite3.connect(path)) as con:
        tables = [r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type='table'")]
        for table in tables:
            names = [r[1] for r in con.execute(f'PRAGMA table_info("{table}")')]
            shown = ", ".join(f'"{c}", typeof("{c}")' for c in names if c not in TIMES)
            out[table] = con.execute(f'SELECT {shown} FROM "{table}" ORDER BY id').fetchall()
    return out


def _checkpoint() -> tuple[str, bytes, bytes]:
    return RunState(Policy(47, seed=0), SharedPPO(), SharedRolloutBuffer()).checkpoint()


def test_the_sqlite_step_rows_equal_sqlalchemys(tmp_path: Path) -> None:
    """The driver gets the JSON columns as text: the same text, NaN and all, SQLAlchemy's
    insert stores, and every other value with the same storage class."""
    fast, run = _store(tmp_path / "fast.sqlite")
    episode = fast.begin_episode(run, 0, 1)
    fast.add_steps(episode, STEPS)
    core, run = _store(tmp_path / "core.sqlite")
    episode = core.begin_episode(run, 0, 1)
    with core.engine.begin() as connection:
        connection.execute(insert(schema.Step), [step_row(episode, t) for t in STEPS])
    fast.close(), core.close()
    assert _rows(tmp_path / "fast.sqlite")["step"] == _rows(tmp_path / "core.sqlite")["step"]
    with closing(sqlite3.connect(tmp_path / "fast.sqlite")) as con:
        stored = [r for (r,) in con.execute("SELECT likelihood FROM step ORDER BY step")]
    assert stored.count("null") == 5 and json.loads(stored[2]) == [0.1, 0.2, 0.3, 0.4]


@pytest.mark.parametrize(
    "value",
    [
        [],
        [0.0, -0.0, 1e-300, 5e-324, 0.1 + 0.2, 1 / 3, 1e22],
        [float("nan"), 1.0],
        [float("inf")],
        [1, 2.5],
        [np.float64(0.5)],
        None,
        {"a": [1.0]},
    ],
)
def test_json_text_is_what_sqlalchemy_stores(value: object) -> None:
    assert json_text(value) == json_values.dumps(value)
    bare = json.dumps(value)
    finite = "NaN" not in bare and "Infinity" not in bare
    assert (json_text(value) == bare) is finite  # standard JSON: no bare NaN or Infinity


@pytest.mark.parametrize(
    "value",
    [
        {"target_kl": math.inf, "nested": [{"loss": math.nan}, -math.inf, 1.0]},
        [math.inf, (1.0, -math.inf)],
        {"__float__": "not a float", "other": 1},  # a user's key that merely looks like the tag
        "Infinity",
        # A value's own objects that look like the tag of a non-finite float read back as
        # themselves (they were read as floats before), at any depth, escapes included.
        {"__float__": "inf"},
        [{"__float__": "nan"}, math.nan],
        {"info": {"__float__": {"__float__": "-inf"}}},
        {"__float__": {"__literal__": "inf"}},
        {"__float__": math.inf},
        {"__float__": [{"__literal__": 1}, "__float__"]},
    ],
)
def test_json_values_round_trip_non_finite_floats_as_standard_json(value: object) -> None:
    text = json_values.dumps(value)
    json.loads(text, parse_constant=_refuse)  # standard JSON: no NaN / Infinity tokens
    assert json_values.dumps(json_values.loads(text)) == text  # reads back to the same value
    assert repr(json_values.loads(text)) == repr(value).replace("(", "[").replace(")", "]")


def test_json_values_reads_what_earlier_versions_wrote() -> None:
    """Texts written before the escape read as they did: the tag of a float, the bare
    tokens, and objects with the tag that are not one (two keys, or another string)."""
    assert math.isinf(json_values.loads('{"__float__": "-inf"}'))
    assert json_values.loads('[NaN, {"a": Infinity}]').__repr__() == "[nan, {'a': inf}]"
    for text in ('{"__float__": "x"}', '{"__float__": "inf", "b": 2}'):
        assert json_values.loads(text) == json.loads(text)


def _refuse(token: str) -> None:
    raise AssertionError(f"non-standard JSON token {token}")


def test_a_deferred_episode_writes_the_rows_a_begun_one_does(tmp_path: Path) -> None:
    checkpoint = _checkpoint()
    for name, deferred in (("begun", False), ("deferred", True)):
        store, run = _store(tmp_path / f"{name}.sqlite")
        for lh_step in range(2):
            episode = store.begin_episode(run, lh_step, 10 + lh_step, deferred=deferred)
            assert (episode < 0) is deferred
            store.finish_episode(episode, METRICS, STATS, checkpoint, STEPS)
        store.close()
    assert _rows(tmp_path / "begun.sqlite") == _rows(tmp_path / "deferred.sqlite")
    with closing(sqlite3.connect(tmp_path / "deferred.sqlite")) as con:
        started, finished = con.execute("SELECT started_at, finished_at FROM episode").fetchone()
    assert started is not None and started <= finished


def test_a_deferred_episode_interrupted_leaves_nothing(tmp_path: Path) -> None:
    """The console's per-step path leaves a ``running`` row for the resumed run to discard;
    a deferred episode that never finished has written nothing at all."""
    store, run = _store(tmp_path / "study.sqlite")
    episode = store.begin_episode(run, 0, 1, deferred=True)
    with pytest.raises(ValueError, match="deferred"):
        store.add_steps(episode, STEPS)
    assert store.counts()["episode"] == store.counts()["step"] == 0
    assert store.discard_incomplete(run) == 0 and store.completed_lh_steps(run) == []
    store.close()


def test_a_finished_episode_is_one_transaction(tmp_path: Path) -> None:
    """A failure inside :meth:`finish_episode` (here: the checkpoint row, already there)
    leaves none of the episode's rows behind, its steps included."""
    checkpoint = _checkpoint()
    store, run = _store(tmp_path / "study.sqlite")
    episode = store.begin_episode(run, 0, 1)
    store.finish_episode(episode, METRICS, STATS, checkpoint)
    before = store.counts()
    with pytest.raises(Exception, match="UNIQUE"):
        store.finish_episode(episode, METRICS, None, checkpoint, STEPS)
    assert store.counts() == before and before["step"] == 0
    store.close()
