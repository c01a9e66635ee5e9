"""The run state a study resumes from: arrays plus a JSON header, never a pickle."""

from __future__ import annotations

import json
import pickle
import sqlite3
from collections.abc import Callable
from contextlib import closing
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from shared_autonomy.buffer import BufferConfig, SharedRolloutBuffer
from shared_autonomy.env import WorldTables, get_encoder, load_layout
from shared_autonomy.policy import CheckpointError, Policy
from shared_autonomy.sppo import SharedPPO, SPPOConfig
from shared_autonomy.store import StudyStore
from shared_autonomy.store.checkpoint import RUN_STATE_VERSION, RunState
from shared_autonomy.study import StudyConfig, run_study
from shared_autonomy.transitions import Source, Transition


def _transition(step: int, source: Source, rating: int = 0, **extra: object) -> Transition:
    rng = np.random.default_rng(step)
    obs = rng.random(47).astype(np.float32)
    probs = np.array([0.1, 0.2, 0.3, 0.4])
    return Transition(
        obs=obs,
        mask=np.array([True, True, False, True]),
        probs=probs,
        action=1,
        source=source,
        behaviour_prob=0.2 + step / 1e9,
        r1=0.1 * step,
        r2=-1.0,
        r3=float(rating),
        r4=0.0,
        reward=0.1 * step - 4.0 + 8 * rating,
        next_obs=obs + np.float32(0.5),
        terminated=False,
        truncated=step == 9,
        lh_step=2,
        step=step,
        cell=(1, -2),
        rating=rating,
        override=source is Source.OVERRIDDEN,
        info={"task_r1": 0.1 * step, "grabbed": True},
        task_reward=0.1 * step,
        **extra,  # type: ignore[arg-type]
    )


def _filled_state() -> RunState:
    policy = Policy(47, seed=3)
    policy.metadata = {"seed": 3}
    sppo = SharedPPO(SPPOConfig(seed=12, target_kl=float("inf")))
    sppo.updates = 4
    buffer = SharedRolloutBuffer(BufferConfig(capacity=5, base_priority={"positive_rating": 0.4}))
    buffer.extend(
        [
            _transition(0, Source.AUTONOMY, rating=1),
            _transition(1, Source.OVERRIDDEN, rating=-1, proposed_by=Source.SHFT),
            _transition(2, Source.SHFT, goal=(2, 3), prior=np.full(4, 0.25), likelihood=np.ones(4)),
            _transition(3, Source.HUMAN, direct_action=1),
        ]
    )
    buffer.commit(np.array([1.5, -0.25, 0.0, 3.0]))
    buffer.add(_transition(9, Source.NEXT_BEST))
    return RunState(policy, sppo, buffer)


def _fields(t: Transition) -> dict[str, object]:
    return {
        k: (v.tolist(), v.dtype.str) if isinstance(v, np.ndarray) else (v, type(v))
        for k, v in vars(t).items()
    }


def _version_2(state: RunState) -> bytes:
    """``state`` laid out as version 2 wrote it: the policy's header in the state's header and
    its weights as ``policy/…`` arrays, every scalar field a JSON column, the samples JSON
    objects (checked against states the version-2 code wrote, issue 17)."""
    from shared_autonomy.policy.archive import read_archive, write_archive

    head, arrays = read_archive(state.to_bytes(), "test")
    head["format_version"] = 2
    head["policy"], weights = read_archive(arrays.pop("policy").tobytes(), "test policy")
    arrays |= {f"policy/{name}": array for name, array in weights.items()}
    buffer = head["buffer"]
    for part in ("episode", "retained"):
        table = arrays.pop(f"{part}/scalars", None)
        names = buffer[part].pop("scalars")
        for name in names:
            buffer[part]["columns"][name] = table[name].tolist()
            buffer[part]["kinds"][name] = "tuple" if table.dtype[name].shape else "plain"
    table = arrays.pop("samples")
    buffer["samples"] = [
        {**dict(zip(table.dtype.names, row.tolist(), strict=True)), "signal": signal}
        for row, signal in zip(table, buffer.pop("signals"), strict=True)
    ]
    return write_archive(head, arrays)


def test_a_run_state_round_trips_exactly() -> None:
    state = _filled_state()
    data = state.to_bytes()
    assert data == state.to_bytes()  # the same state, the same bytes
    again = RunState.from_bytes(data)
    assert again.policy.weights_sha256() == state.policy.weights_sha256()
    assert again.policy.metadata == {"seed": 3} and again.policy.config == state.policy.config
    assert again.sppo.config == state.sppo.config and again.sppo.updates == 4
    assert again.buffer.config == state.buffer.config
    assert again.buffer.counter == state.buffer.counter == 3
    assert len(again.buffer.retained) == 3 and len(again.buffer.episode) == 1
    for a, b in zip(again.buffer.retained, state.buffer.retained, strict=True):
        assert (a.target, a.base, a.age, a.order, a.signal) == (
            b.target,
            b.base,
            b.age,
            b.order,
            b.signal,
        )
        assert _fields(a.transition) == _fields(b.transition)
    assert _fields(again.buffer.episode[0]) == _fields(state.buffer.episode[0])
    np.testing.assert_array_equal(again.buffer.priority_weights(), state.buffer.priority_weights())


def test_the_resumed_update_equals_the_uninterrupted_one() -> None:
    state = _filled_state()
    state.buffer.commit(np.zeros(1))
    again = RunState.from_bytes(state.to_bytes())
    episode = [_transition(k, Source.AUTONOMY, rating=(-1) ** k) for k in range(8)]
    stats = [s.sppo.update(s.policy, s.buffer, [*episode]).as_dict() for s in (state, again)]
    for s in stats:
        s.pop("duration_s")
    assert stats[0] == stats[1]
    assert again.policy.weights_sha256() == state.policy.weights_sha256()


def test_the_state_is_an_archive_of_arrays_and_a_versioned_json_header() -> None:
    import io

    with np.load(io.BytesIO(_filled_state().to_bytes()), allow_pickle=False) as archive:
        assert all(archive[name].dtype != object for name in archive.files)
        header = json.loads(bytes(archive["__header__"]).decode())
    assert header["format"] == "shared-autonomy-run-state"
    assert header["format_version"] == RUN_STATE_VERSION
    future = RunState(Policy(47, seed=0), SharedPPO(), SharedRolloutBuffer())
    from shared_autonomy.policy.archive import read_archive, write_archive

    head, arrays = read_archive(future.to_bytes(), "test")
    head["format_version"] = RUN_STATE_VERSION + 1
    with pytest.raises(CheckpointError, match="format_version"):
        RunState.from_bytes(write_archive(head, arrays))


def test_a_state_of_the_previous_version_is_refused_with_how_to_rerun() -> None:
    """Version 1 named ``Transition``'s fields ``episode`` and ``satisfaction`` (now
    ``lh_step`` and ``rating``): such a state is refused, never half-read."""
    from shared_autonomy.policy.archive import read_archive, write_archive

    assert RUN_STATE_VERSION == 4
    head, arrays = read_archive(_version_2(_filled_state()), "test")
    columns = head["buffer"]["episode"]["columns"]
    assert "lh_step" in columns and "rating" in columns and "episode" not in columns
    columns["episode"], columns["satisfaction"] = columns.pop("lh_step"), columns.pop("rating")
    head["format_version"] = 1
    with pytest.raises(CheckpointError) as refused:
        RunState.from_bytes(write_archive(head, arrays))
    message = str(refused.value)
    assert "format_version = 1" in message and "reads format_version 2 or 3 or 4" in message
    assert "rerun the study into a new database (another --db)" in message


class _WritesOnUnpickle:
    """A pickle payload that writes a file when it is unpickled."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def __reduce__(self) -> tuple[object, tuple[Path, str]]:
        return (Path.write_text, (self.path, "unpickled: code ran"))


@pytest.fixture(scope="module")
def policy_path(tmp_path_factory: pytest.TempPathFactory) -> str:
    tables = WorldTables.of(load_layout("paper"))
    policy = Policy(get_encoder("paper").size(tables), seed=7)
    return str(policy.save(tmp_path_factory.mktemp("policy") / "pi0.pt"))


def test_resuming_a_tampered_checkpoint_refuses_it_and_runs_nothing(
    policy_path: str, tmp_path: Path
) -> None:
    canary = tmp_path / "canary.txt"
    pickle.loads(pickle.dumps(_WritesOnUnpickle(canary)))
    assert canary.read_text() == "unpickled: code ran"  # the payload does what it says

    db = tmp_path / "study.sqlite"
    config = StudyConfig(participants=1, episodes=2, experiments=("EXP-3",), policy=policy_path)
    run_study(config, db)
    target = tmp_path / "written-by-the-payload.txt"
    payload = pickle.dumps(_WritesOnUnpickle(target))
    with closing(sqlite3.connect(db)) as con:
        # The run stopped in its second episode (half-written: kept until the run can go
        # on, it was deleted before the refusal), and someone replaced its resume state.
        con.execute("DELETE FROM questionnaire")
        con.execute("UPDATE episode SET status = 'running' WHERE lh_step = 1")
        con.execute("DELETE FROM checkpoint WHERE episode_id IN "
                    "(SELECT id FROM episode WHERE lh_step = 1)")  # fmt: skip
        con.execute("UPDATE run SET status = 'running'")
        con.execute("UPDATE checkpoint SET state = ?", (payload,))
        con.commit()
    before = StudyStore(db).counts()
    with pytest.raises(CheckpointError, match=r"Python pickle, which is never loaded") as error:
        run_study(config, db)
    assert "new database (another --db)" in str(error.value)
    assert not target.exists()
    assert StudyStore(db).counts() == before


def test_the_command_line_refuses_a_pickled_state_with_exit_2(
    policy_path: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from shared_autonomy.cli import main

    db = tmp_path / "old.sqlite"
    args = ["study", "--participants", "1", "--episodes", "2", "--experiments", "1"]
    args += ["--policy", policy_path, "--db", str(db), "--out", str(tmp_path), "--no-analysis"]
    assert main([*args, "--quiet"]) == 0
    with closing(sqlite3.connect(db)) as con:  # as an earlier version wrote it: a pickle
        con.execute("DELETE FROM questionnaire")
        con.execute("DELETE FROM episode WHERE lh_step = 1")
        con.execute("UPDATE run SET status = 'running'")
        con.execute("UPDATE checkpoint SET state = ?", (pickle.dumps((1, 2, 3)),))
        con.execute("ALTER TABLE step RENAME COLUMN rating TO satisfaction")  # an older name
        con.commit()
        tables = con.execute("SELECT sql FROM sqlite_master ORDER BY name").fetchall()
    assert main([*args, "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "earlier shared-autonomy" in err and "new database" in err
    # Refused before the database was opened to write: its older tables were brought to
    # today's first, so the version that wrote it could no longer read it.
    with closing(sqlite3.connect(db)) as con:
        assert con.execute("SELECT sql FROM sqlite_master ORDER BY name").fetchall() == tables


def test_a_person_joins_though_another_run_holds_a_pickled_state(
    policy_path: str, tmp_path: Path
) -> None:
    """Only the study runner resumes every unfinished run; a person joining at the console
    resumes only their own, so another participant's earlier-version state is no reason to
    refuse them (it is refused when that run is resumed)."""
    from shared_autonomy.study.runner import prepare_human

    db = tmp_path / "study.sqlite"
    config = StudyConfig(participants=1, episodes=2, experiments=("EXP-1",), policy=policy_path)
    run_study(config, db)
    with closing(sqlite3.connect(db)) as con:
        con.execute("DELETE FROM questionnaire")
        con.execute("DELETE FROM episode WHERE lh_step = 1")
        con.execute("UPDATE run SET status = 'running'")
        con.execute("UPDATE checkpoint SET state = ?", (pickle.dumps((1, 2, 3)),))
        con.commit()
    store, _, runs = prepare_human(config, db, "H01")
    store.close()
    assert [r.experiment for r in runs] == ["EXP-1"]
    with pytest.raises(CheckpointError, match="Python pickle"):
        run_study(config, db)


def test_a_database_of_a_newer_schema_is_refused_unchanged(
    policy_path: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``study.schema_version`` was written and never read: a newer version's database was
    resumed, and written, by this one."""
    from shared_autonomy.cli import main

    db = tmp_path / "new.sqlite"
    args = ["study", "--participants", "1", "--episodes", "2", "--experiments", "1"]
    args += ["--policy", policy_path, "--db", str(db), "--out", str(tmp_path), "--no-analysis"]
    assert main([*args, "--quiet"]) == 0
    with closing(sqlite3.connect(db)) as con:
        con.execute("DELETE FROM questionnaire")
        con.execute("DELETE FROM episode WHERE lh_step = 1")
        con.execute("UPDATE run SET status = 'running'")
        con.execute("UPDATE study SET schema_version = 99")
        # ... which changed the study row too: read first, the version is what is refused
        con.execute("ALTER TABLE study RENAME COLUMN settings TO configuration")
        con.commit()
        tables = con.execute("SELECT sql FROM sqlite_master ORDER BY name").fetchall()
    assert main([*args, "--quiet"]) == 2
    assert "written by a newer shared-autonomy (schema version 99" in capsys.readouterr().err
    with closing(sqlite3.connect(db)) as con:
        assert con.execute("SELECT sql FROM sqlite_master ORDER BY name").fetchall() == tables


def _same_state(a: RunState, b: RunState) -> None:
    assert a.policy.weights_sha256() == b.policy.weights_sha256()
    assert a.policy.metadata == b.policy.metadata and a.sppo.state() == b.sppo.state()
    assert a.buffer.config == b.buffer.config and a.buffer.counter == b.buffer.counter
    assert len(a.buffer.retained) == len(b.buffer.retained)
    for x, y in zip(a.buffer.retained, b.buffer.retained, strict=True):
        assert (x.target, x.base, x.age, x.order, x.signal) == (
            y.target,
            y.base,
            y.age,
            y.order,
            y.signal,
        )
        assert type(x.target) is type(y.target) and type(x.age) is type(y.age)
        assert _fields(x.transition) == _fields(y.transition)
    assert [_fields(t) for t in a.buffer.episode] == [_fields(t) for t in b.buffer.episode]


def test_a_version_2_state_still_reads_as_the_same_state() -> None:
    """Databases written before version 3 resume: their states read as the state itself."""
    state = _filled_state()
    again = RunState.from_bytes(_version_2(state))
    _same_state(again, RunState.from_bytes(state.to_bytes()))
    assert again.to_bytes() == state.to_bytes()


def test_the_checkpoint_row_hashes_and_writes_the_policy_once() -> None:
    """The row's state names the policy in its ``policy`` column instead of holding it again:
    read with that file it is the self-contained state; without it, or with another policy's
    file, it is refused, naming what to give."""
    from shared_autonomy.policy.archive import read_archive

    state = _filled_state()
    sha, policy, data = state.checkpoint()
    assert sha == state.policy.weights_sha256() and policy == state.policy.to_bytes()
    assert Policy.from_bytes(policy).weights_sha256() == sha
    whole = state.to_bytes()
    assert whole == state.to_bytes(policy)
    assert len(data) < len(whole) - len(policy) + 1024  # the policy's bytes are not in it
    head, arrays = read_archive(data, "test")
    assert "policy" not in arrays and head["policy_beside"] == sha
    again = RunState.from_bytes(data, policy=policy)
    _same_state(again, RunState.from_bytes(whole))
    assert again.to_bytes() == whole
    with pytest.raises(CheckpointError, match="policy column: read the state with it"):
        RunState.from_bytes(data)
    other = Policy(47, seed=1).to_bytes()
    with pytest.raises(CheckpointError, match="is not the one the state names"):
        RunState.from_bytes(data, policy=other)


def test_a_version_3_state_still_reads_as_the_same_state() -> None:
    """Version 3 is version 4's self-contained state under the older number (its rows held
    the policy twice): such a state reads as itself."""
    state = _filled_state()
    _same_state(RunState.from_bytes(_version_3(state)), state)


def test_columns_of_mixed_or_numpy_types_read_back_as_json_gives_them() -> None:
    """A field stacked into the ``scalars`` table only when every value is of one Python
    type: numpy scalars and an int among floats take the JSON path, as in version 2."""
    from shared_autonomy.policy.archive import read_archive

    state = _filled_state()
    odd = replace(_transition(5, Source.AUTONOMY), r2=np.float64(-1.0), r4=0)
    huge = replace(_transition(6, Source.AUTONOMY), action=np.int64(2), step=2**70)
    state.buffer.extend([odd, huge])
    data = state.to_bytes()
    head, _ = read_archive(data, "test")
    episode = head["buffer"]["episode"]
    assert {"r2", "r4", "action", "step"} <= set(episode["columns"])
    assert {"r1", "reward", "cell", "terminated"} <= set(episode["scalars"])
    again = RunState.from_bytes(data)
    _same_state(again, RunState.from_bytes(_version_2(state)))
    first, second = again.buffer.episode[-2:]
    assert (type(first.r2), type(first.r4), type(second.action)) == (float, int, int)
    assert second.step == 2**70


def test_the_embedded_policy_is_read_as_an_archive_never_as_a_pickle(tmp_path: Path) -> None:
    from shared_autonomy.policy.archive import read_archive, write_archive

    head, arrays = read_archive(_filled_state().to_bytes(), "test")
    target = tmp_path / "written-by-the-payload.txt"
    for payload in (pickle.dumps(_WritesOnUnpickle(target)), _torch_file(tmp_path)):
        arrays["policy"] = np.frombuffer(payload, dtype=np.uint8)
        with pytest.raises(CheckpointError, match="policy"):
            RunState.from_bytes(write_archive(head, arrays))
    assert not target.exists()


def _torch_file(tmp_path: Path) -> bytes:
    import torch

    torch.save({"weights": {}}, tmp_path / "policy.pt")
    return (tmp_path / "policy.pt").read_bytes()


def _contents(db: Path) -> dict[str, pd.DataFrame]:
    from shared_autonomy.store import read_study_frames

    volatile = {"id", "episode_id", "step_id", "update_id", "run_id", "started_at"}
    volatile |= {"finished_at", "duration_s", "stats"}
    frames = read_study_frames(str(db))
    out = {}
    for name in ("episodes", "steps", "updates", "checkpoints", "questionnaire"):
        frame = frames[name].drop(columns=[c for c in frames[name] if c in volatile])
        out[name] = frame.reset_index(drop=True)
    return out


def _version_3(state: RunState) -> bytes:
    """``state`` as version 3 wrote it: self-contained, the policy's file embedded."""
    from shared_autonomy.policy.archive import read_archive, write_archive

    head, arrays = read_archive(state.to_bytes(), "test")
    head["format_version"] = 3
    return write_archive(head, arrays)


@pytest.mark.parametrize("older", [_version_2, _version_3])
def test_a_database_of_older_states_resumes_to_the_uninterrupted_study(
    policy_path: str, tmp_path: Path, older: Callable[[RunState], bytes]
) -> None:
    """An existing database (states of version 2, or 3: the policy embedded in every row's
    state) stopped after its second episode continues, from that state, to the study run
    without interruption."""
    config = StudyConfig(participants=1, episodes=3, experiments=("EXP-5",), policy=policy_path)
    whole, resumed = tmp_path / "whole.sqlite", tmp_path / "resumed.sqlite"
    run_study(config, whole)
    resumed.write_bytes(whole.read_bytes())
    with closing(sqlite3.connect(resumed)) as con:
        (last,) = con.execute("SELECT id FROM episode WHERE lh_step = 2").fetchone()
        for table in ("step", "update", "checkpoint"):
            con.execute(f'DELETE FROM "{table}" WHERE episode_id = ?', (last,))
        con.execute("DELETE FROM episode WHERE id = ?", (last,))
        con.execute("DELETE FROM questionnaire")
        con.execute("UPDATE run SET status = 'running'")
        rows = con.execute("SELECT id, state, policy FROM checkpoint").fetchall()
        for row_id, state, policy in rows:
            old = older(RunState.from_bytes(state, policy=policy))
            con.execute("UPDATE checkpoint SET state = ? WHERE id = ?", (old, row_id))
        con.commit()
    run_study(config, resumed)
    left, right = _contents(resumed), _contents(whole)
    for name, frame in left.items():
        pd.testing.assert_frame_equal(frame, right[name], check_dtype=False, obj=name)
