"""The state a study run resumes from, stored with each episode: data, never code.

After every episode the runner stores a :class:`RunState` in the episode's ``checkpoint``
row: the policy (its checkpoint file, :mod:`shared_autonomy.policy.checkpoint`, as one
``uint8`` member ``policy``), the shared PPO (:meth:`SharedPPO.state`: settings and update
count), the shared rollout buffer (settings, insertion counter, the current episode and the
retained samples with their targets, priorities and ages) and, for an arbitration that learns
across episodes (:class:`~shared_autonomy.arbitration.base.Learns`: ``route``), what it has
learned (header ``arbitration``; absent for the others, whose states are as before). It is
one explicit archive (:mod:`shared_autonomy.policy.archive`): arrays plus a JSON header with
:data:`RUN_STATE_VERSION`, read with ``allow_pickle=False``, the embedded policy file too.
Resuming a database someone else wrote therefore runs nothing it holds.
:meth:`RunState.checkpoint` gives the whole ``checkpoint`` row, the policy hashed and written
once: in the row's ``policy`` column, and not again in its ``state``, whose header names the
policy's hash instead (version 4; a third less data per episode, written and kept). Read such
a state with the row's policy file (``RunState.from_bytes(state, policy=...)``, what
:meth:`StudyStore.last_state <shared_autonomy.store.database.StudyStore.last_state>` gives);
:meth:`RunState.to_bytes` is self-contained, the policy embedded. States of version 3 (the
policy always embedded) and 2 (the policy's header and weights spread over the state's own
header and ``policy/…`` arrays) are still read.

Databases written before this format hold a Python pickle there; they are refused
unread (:class:`~shared_autonomy.policy.CheckpointError`, telling how to rerun).

>>> from shared_autonomy.policy import Policy
>>> state = RunState(Policy(47, seed=0), SharedPPO(), SharedRolloutBuffer())
>>> again = RunState.from_bytes(state.to_bytes())
>>> again.policy.weights_sha256() == state.policy.weights_sha256(), again.sppo.updates
(True, 0)
>>> sha, policy, row_state = state.checkpoint()      # the checkpoint row: the policy once
>>> RunState.from_bytes(row_state, policy=policy).policy.weights_sha256() == sha
True
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from enum import Enum
from itertools import chain
from operator import attrgetter
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shared_autonomy.buffer import BufferConfig, Retained, SharedRolloutBuffer, Signal
from shared_autonomy.policy.archive import (
    CheckpointError,
    check_format,
    is_pickle,
    read_archive,
    write_archive,
)
from shared_autonomy.policy.checkpoint import policy_from_parts, policy_parts, policy_to_bytes
from shared_autonomy.policy.network import Policy
from shared_autonomy.sppo import SharedPPO
from shared_autonomy.transitions import Source, Transition

RUN_STATE_FORMAT = "shared-autonomy-run-state"
#: Version of the run-state layout written now; a state of a version not in
#: :data:`READ_VERSIONS` is refused.
RUN_STATE_VERSION = 4
#: Versions still read: 2 held the policy as ``policy/…`` arrays and a ``policy`` header entry;
#: 3 always embedded the policy's file (4 leaves it out of a checkpoint row's state).
READ_VERSIONS = (2, 3, 4)
_FIX = "rerun the study into a new database (another --db)"

#: Why a pickled state is refused, and what to do instead.
PICKLED_STATE = (
    "this study database was written by an earlier shared-autonomy: its resume state is a "
    "Python pickle, which is never loaded (resuming would run whatever code its bytes hold). "
    "Rerun the study into a new database (another --db); this one's finished episodes can "
    "still be exported and analysed"
)


@dataclass
class RunState:
    """The policy, shared PPO and buffer of a run after one of its episodes, and what its
    arbitration has learned."""

    policy: Policy
    sppo: SharedPPO
    buffer: SharedRolloutBuffer
    learned: dict[str, float] = field(default_factory=dict)
    """What the run's arbitration has learned (:func:`~shared_autonomy.arbitration.learned_of`;
    ``{}`` for a rule that learns nothing, and in a state written before it was kept)."""

    def checkpoint(self) -> tuple[str, bytes, bytes]:
        """The ``checkpoint`` row's ``(sha256, policy, state)``: the policy's weights hash, its
        checkpoint file (what :meth:`Policy.to_bytes` gives) and the state without it (its
        header names the policy's hash: read it with ``from_bytes(state, policy=policy)``).
        The policy is hashed and written once."""
        header, arrays = policy_parts(self.policy)
        sha = str(header["sha256"])
        return sha, write_archive(header, arrays), self._archive(None, sha)

    def to_bytes(self, policy_file: bytes | None = None) -> bytes:
        """The state as one self-contained archive, the policy's checkpoint file embedded
        (``policy_file`` when the caller has it already)."""
        if policy_file is None:
            policy_file = policy_to_bytes(self.policy)
        return self._archive(policy_file, None)

    def _archive(self, policy_file: bytes | None, policy_beside: str | None) -> bytes:
        """The archive with the policy's file embedded, or (``policy_file`` None) without it
        and the hash ``policy_beside`` of the policy kept beside it."""
        buffer = self.buffer
        episode, episode_arrays = _encode(buffer.episode)
        retained, retained_arrays = _encode([r.transition for r in buffer.retained])
        arrays = {} if policy_file is None else {"policy": np.frombuffer(policy_file, np.uint8)}
        arrays |= {f"episode/{k}": v for k, v in episode_arrays.items()}
        arrays |= {f"retained/{k}": v for k, v in retained_arrays.items()}
        arrays["samples"] = _table(
            {
                "target": np.array([r.target for r in buffer.retained], dtype=np.float64),
                "base": np.array([r.base for r in buffer.retained], dtype=np.float64),
                "age": np.array([r.age for r in buffer.retained], dtype=np.int64),
                "order": np.array([r.order for r in buffer.retained], dtype=np.int64),
            }
        )
        signals = [None if r.signal is None else r.signal.value for r in buffer.retained]
        header = {
            "format": RUN_STATE_FORMAT,
            "format_version": RUN_STATE_VERSION,
            "sppo": self.sppo.state(),
            "buffer": {
                "config": buffer.config.to_dict(),
                "counter": buffer.counter,
                "episode": episode,
                "retained": retained,
                "signals": signals,
            },
        }
        if self.learned:
            header["arbitration"] = dict(self.learned)
        if policy_beside is not None:
            header["policy_beside"] = policy_beside
        return write_archive(header, arrays)

    @classmethod
    def from_bytes(
        cls, data: bytes, what: str = "the run's resume state", policy: bytes | None = None
    ) -> RunState:
        """The state :meth:`to_bytes` or :meth:`checkpoint` wrote; ``policy`` is the policy
        file of the checkpoint row, which a row's state names instead of holding it.

        Raises:
            CheckpointError: a pickle (a database of an earlier version; refused unread),
                another format or version, a policy failing its hash, or a row's state
                without its row's policy (or with another).
        """
        if is_pickle(data):
            raise CheckpointError(PICKLED_STATE)
        header, arrays = read_archive(data, what)
        check_format(header, RUN_STATE_FORMAT, READ_VERSIONS, what, _FIX)
        try:
            return cls(
                _policy(header, arrays, f"{what}'s policy", policy),
                SharedPPO.from_state(header["sppo"]),
                _buffer(header["buffer"], arrays),
                _learned(header.get("arbitration", {})),
            )
        except (KeyError, TypeError, ValueError, IndexError) as error:
            raise CheckpointError(
                f"{what} is incomplete or malformed ({type(error).__name__}: {error}); {_FIX}"
            ) from None


def _policy(
    header: Mapping[str, Any],
    arrays: Mapping[str, NDArray[Any]],
    what: str,
    beside: bytes | None,
) -> Policy:
    """The state's policy: its embedded checkpoint file (versions 3 and 4), or the file kept
    beside it (``beside``, a checkpoint row's, version 4) with the hash the state names, each
    read as an archive only (never as torch's format); or its header entry and ``policy/…``
    arrays (version 2)."""
    if header["format_version"] == 2:
        return policy_from_parts(header["policy"], _under(arrays, "policy"), what)
    if "policy" in arrays:
        return policy_from_parts(*read_archive(arrays["policy"].tobytes(), what), what)
    if beside is None:
        raise CheckpointError(
            f"{what} is kept beside the state, in its checkpoint row's policy column: read the "
            "state with it (StudyStore.last_state gives both)"
        )
    policy_header, policy_arrays = read_archive(beside, what)
    named = header.get("policy_beside")
    if policy_header.get("sha256") != named:
        raise CheckpointError(
            f"{what} is not the one the state names (weights {policy_header.get('sha256')!r}, "
            f"the state names {named!r}): give the policy file of the same checkpoint row"
        )
    return policy_from_parts(policy_header, policy_arrays, what)


def _learned(value: Any) -> dict[str, float]:
    if not isinstance(value, dict) or not all(
        isinstance(k, str) and isinstance(v, (int, float)) and not isinstance(v, bool)
        for k, v in value.items()
    ):
        raise ValueError(f"arbitration {value!r} is not a mapping of names to numbers")
    return {k: float(v) for k, v in value.items()}


def _buffer(header: Mapping[str, Any], arrays: Mapping[str, NDArray[Any]]) -> SharedRolloutBuffer:
    episode = _decode(header["episode"], _under(arrays, "episode"))
    items = _decode(header["retained"], _under(arrays, "retained"))
    samples = _samples(header, arrays)
    if len(samples) != len(items):
        raise ValueError(f"{len(samples)} retained samples for {len(items)} transitions")
    retained = [
        Retained(
            transition,
            target=float(s["target"]),
            base=float(s["base"]),
            age=int(s["age"]),
            order=int(s["order"]),
            signal=None if s["signal"] is None else Signal(s["signal"]),
        )
        for transition, s in zip(items, samples, strict=True)
    ]
    config = BufferConfig.from_dict(header["config"])
    return SharedRolloutBuffer.restore(config, episode, retained, int(header["counter"]))


def _samples(header: Mapping[str, Any], arrays: Mapping[str, NDArray[Any]]) -> list[Any]:
    """The retained samples' ``target``, ``base``, ``age``, ``order`` and ``signal``, one
    mapping each: a table and a list of signals (version 3), or JSON objects (version 2)."""
    if "samples" in header:
        return list(header["samples"])
    columns = _untable(arrays["samples"])
    columns["signal"] = header["signals"]
    if len(columns["signal"]) != len(columns["target"]):
        raise ValueError(f"{len(columns['signal'])} signals for {len(columns['target'])} samples")
    return [dict(zip(columns, row, strict=True)) for row in zip(*columns.values(), strict=True)]


def _under(arrays: Mapping[str, NDArray[Any]], prefix: str) -> dict[str, NDArray[Any]]:
    start = f"{prefix}/"
    return {k[len(start) :]: v for k, v in arrays.items() if k.startswith(start)}


def _encode(transitions: Sequence[Transition]) -> tuple[dict[str, Any], dict[str, NDArray[Any]]]:
    """Transitions by field: array fields stacked (one row each, with a ``.present`` mask
    where some are ``None``); the fields whose values are of one type throughout (see
    :func:`_typed`) as the named fields of one table ``scalars``, listed in the header; the
    others as JSON columns with how to rebuild them. Binary rather than JSON, most numbers
    are neither printed nor parsed."""
    columns: dict[str, list[Any]] = {}
    kinds: dict[str, str] = {}
    scalars: dict[str, NDArray[Any]] = {}
    arrays: dict[str, NDArray[Any]] = {}
    for name in _FIELDS if transitions else ():
        values = list(map(attrgetter(name), transitions))
        first = next((v for v in values if v is not None), None)
        if isinstance(first, np.ndarray):
            present = [v is not None for v in values]
            fill = np.zeros_like(first)
            arrays[name] = np.stack([fill if v is None else v for v in values])
            if not all(present):
                arrays[f"{name}.present"] = np.array(present)
            continue
        typed = _typed(values)
        if typed is not None:
            scalars[name] = typed
            continue
        kinds[name] = "plain" if first is None else _kind(first)
        columns[name] = values if _all_json(values) else [_plain(v) for v in values]
    if scalars:
        arrays["scalars"] = _table(scalars)
    header = {"n": len(transitions), "columns": columns, "kinds": kinds, "scalars": [*scalars]}
    return header, arrays


_FIELDS = tuple(f.name for f in fields(Transition))

_DTYPES: dict[type, type[np.generic]] = {bool: np.bool_, int: np.int64, float: np.float64}
"""The array type of a column whose values are all of one of these Python types (exactly:
``.tolist()`` gives back values of that type)."""


def _typed(values: Sequence[Any]) -> NDArray[Any] | None:
    """``values`` as one array when they are all of one type of :data:`_DTYPES`, or all tuples
    of one length of ``int`` (rows of an ``int64`` matrix); ``None`` for any other column."""
    types = set(map(type, values))
    if len(types) != 1:
        return None
    (kind,) = types
    if kind is tuple:
        if len(set(map(len, values))) != 1 or set(map(type, chain(*values))) != {int}:
            return None
        kind = int
    if kind not in _DTYPES:
        return None
    try:
        return np.array(values, dtype=_DTYPES[kind])
    except OverflowError:  # an int beyond int64 stays a JSON number
        return None


def _table(columns: Mapping[str, NDArray[Any]]) -> NDArray[Any]:
    """Equally long columns as one structured array, a named field each (a matrix column as a
    field of that row shape): one archive member, read back without a pickle."""
    n = len(next(iter(columns.values())))
    table = np.empty(n, dtype=[(name, a.dtype, a.shape[1:]) for name, a in columns.items()])
    for name, column in columns.items():
        table[name] = column
    return table


def _untable(table: NDArray[Any]) -> dict[str, list[Any]]:
    """The columns of a :func:`_table`, as Python values (a row-shaped field as tuples)."""
    if table.dtype.names is None or table.ndim != 1:
        raise ValueError(f"a table must be a 1-d structured array, not {table.dtype}")
    columns: dict[str, list[Any]] = {}
    for name in table.dtype.names:
        values = table[name].tolist()
        columns[name] = [tuple(v) for v in values] if table.dtype[name].shape else values
    return columns


_JSON_TYPES = frozenset({bool, int, float, str, type(None)})
"""Types JSON writes and reads back as they are (exactly these: ``np.float64`` is a float
subclass, and is converted)."""


def _all_json(values: Iterable[Any]) -> bool:
    """True when every value is of one of :data:`_JSON_TYPES` (most columns are)."""
    return _JSON_TYPES.issuperset(map(type, values))


def _kind(value: object) -> str:
    if isinstance(value, Source):
        return "source"
    return "tuple" if isinstance(value, tuple) else "plain"


def _plain(value: Any) -> Any:
    """``value`` as JSON keeps it: enums by value, tuples as lists, numpy scalars as Python."""
    kind = type(value)
    if kind in _JSON_TYPES:
        return value
    if kind is tuple and _all_json(value):
        return value  # JSON writes it as a list
    if kind is dict and set(map(type, value)) <= {str} and _all_json(value.values()):
        return value
    if isinstance(value, Enum):
        return value.value
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    return value.item() if isinstance(value, np.generic) else value


def _same(value: Any) -> Any:
    return value


def _decode(header: Mapping[str, Any], arrays: Mapping[str, NDArray[Any]]) -> list[Transition]:
    n = int(header["n"])
    rebuild: dict[str, Callable[[Any], Any]] = {"source": Source, "tuple": tuple, "plain": _same}
    columns: dict[str, list[Any]] = {
        name: [None if v is None else rebuild[header["kinds"][name]](v) for v in values]
        for name, values in header["columns"].items()
    }
    if header.get("scalars"):  # version 2 has none
        table = _untable(arrays["scalars"])
        if sorted(table) != sorted(header["scalars"]):
            raise ValueError(f"the scalars table holds {sorted(table)}, not {header['scalars']}")
        columns |= table
    for name, array in arrays.items():
        if name != "scalars" and not name.endswith(".present"):
            present = arrays.get(f"{name}.present", np.ones(n, dtype=bool))
            columns[name] = [array[i].copy() if present[i] else None for i in range(n)]
    if any(len(values) != n for values in columns.values()):
        raise ValueError(f"a transition column does not hold {n} values")
    return [Transition(**{name: values[i] for name, values in columns.items()}) for i in range(n)]
