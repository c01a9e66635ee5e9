"""The state a study run resumes from, stored with each episode: data, never code.

After every episode the runner stores a :class:`RunState` in the episode's ``checkpoint``
row: the policy (its checkpoint header and weights, :mod:`shared_autonomy.policy.checkpoint`),
the shared PPO (:meth:`SharedPPO.state`: settings and update count) and the shared rollout
buffer (settings, insertion counter, the current episode and the retained samples with their
targets, priorities and ages). It is one explicit archive
(:mod:`shared_autonomy.policy.archive`): arrays plus a JSON header with
:data:`RUN_STATE_VERSION`, read with ``allow_pickle=False``. Resuming a database someone
else wrote therefore runs nothing it holds.

Databases written before this format hold a Python pickle there; they are refused
unread (:class:`~shared_autonomy.policy.CheckpointError`, telling how to rerun).

>>> from shared_autonomy.policy import Policy
>>> state = RunState(Policy(47, seed=0), SharedPPO(), SharedRolloutBuffer())
>>> again = RunState.from_bytes(state.to_bytes())
>>> again.policy.weights_sha256() == state.policy.weights_sha256(), again.sppo.updates
(True, 0)
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, fields
from enum import Enum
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
from shared_autonomy.policy.checkpoint import policy_from_parts, policy_parts
from shared_autonomy.policy.network import Policy
from shared_autonomy.sppo import SharedPPO
from shared_autonomy.transitions import Source, Transition

RUN_STATE_FORMAT = "shared-autonomy-run-state"
#: Version of the run-state layout; a state of another version is refused.
RUN_STATE_VERSION = 2

#: Why a pickled state is refused, and what to do instead.
PICKLED_STATE = (
    "this study database was written by an earlier shared-autonomy: its resume state is a "
    "Python pickle, which is never loaded (resuming would run whatever code its bytes hold). "
    "Rerun the study into a new database (another --db); this one's finished episodes can "
    "still be exported and analysed"
)


@dataclass
class RunState:
    """The policy, shared PPO and buffer of a run after one of its episodes."""

    policy: Policy
    sppo: SharedPPO
    buffer: SharedRolloutBuffer

    def to_bytes(self) -> bytes:
        """The archive stored in the ``checkpoint.state`` column."""
        policy_header, policy_arrays = policy_parts(self.policy)
        arrays = {f"policy/{name}": array for name, array in policy_arrays.items()}
        buffer = self.buffer
        episode, episode_arrays = _encode(buffer.episode)
        retained, retained_arrays = _encode([r.transition for r in buffer.retained])
        arrays |= {f"episode/{k}": v for k, v in episode_arrays.items()}
        arrays |= {f"retained/{k}": v for k, v in retained_arrays.items()}
        samples = [
            {"target": r.target, "base": r.base, "age": r.age, "order": r.order,
             "signal": None if r.signal is None else r.signal.value}
            for r in buffer.retained
        ]  # fmt: skip
        header = {
            "format": RUN_STATE_FORMAT,
            "format_version": RUN_STATE_VERSION,
            "policy": policy_header,
            "sppo": self.sppo.state(),
            "buffer": {
                "config": buffer.config.to_dict(),
                "counter": buffer.counter,
                "episode": episode,
                "retained": retained,
                "samples": samples,
            },
        }
        return write_archive(header, arrays)

    @classmethod
    def from_bytes(cls, data: bytes, what: str = "the run's resume state") -> RunState:
        """The state :meth:`to_bytes` wrote.

        Raises:
            CheckpointError: a pickle (a database of an earlier version; refused unread),
                another format or version, or a policy failing its hash.
        """
        if is_pickle(data):
            raise CheckpointError(PICKLED_STATE)
        header, arrays = read_archive(data, what)
        check_format(
            header,
            RUN_STATE_FORMAT,
            RUN_STATE_VERSION,
            what,
            "rerun the study into a new database (another --db)",
        )
        try:
            return cls(
                policy_from_parts(header["policy"], _under(arrays, "policy"), f"{what}'s policy"),
                SharedPPO.from_state(header["sppo"]),
                _buffer(header["buffer"], arrays),
            )
        except (KeyError, TypeError, ValueError, IndexError) as error:
            raise CheckpointError(
                f"{what} is incomplete or malformed ({type(error).__name__}: {error}); rerun "
                "the study into a new database (another --db)"
            ) from None


def _buffer(header: Mapping[str, Any], arrays: Mapping[str, NDArray[Any]]) -> SharedRolloutBuffer:
    episode = _decode(header["episode"], _under(arrays, "episode"))
    items = _decode(header["retained"], _under(arrays, "retained"))
    samples = header["samples"]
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


def _under(arrays: Mapping[str, NDArray[Any]], prefix: str) -> dict[str, NDArray[Any]]:
    start = f"{prefix}/"
    return {k[len(start) :]: v for k, v in arrays.items() if k.startswith(start)}


def _encode(transitions: Sequence[Transition]) -> tuple[dict[str, Any], dict[str, NDArray[Any]]]:
    """Transitions by field: array fields stacked (one row each, with a ``.present`` mask
    where some are ``None``), the others as JSON columns with how to rebuild them."""
    columns: dict[str, list[Any]] = {}
    kinds: dict[str, str] = {}
    arrays: dict[str, NDArray[Any]] = {}
    for name in (f.name for f in fields(Transition)) if transitions else ():
        values = [getattr(t, name) for t in transitions]
        given = [v for v in values if v is not None]
        if given and isinstance(given[0], np.ndarray):
            fill = np.zeros_like(given[0])
            arrays[name] = np.stack([fill if v is None else v for v in values])
            if len(given) < len(values):
                arrays[f"{name}.present"] = np.array([v is not None for v in values])
            continue
        kinds[name] = _kind(given[0]) if given else "plain"
        columns[name] = [_plain(v) for v in values]
    return {"n": len(transitions), "columns": columns, "kinds": kinds}, arrays


def _kind(value: object) -> str:
    if isinstance(value, Source):
        return "source"
    return "tuple" if isinstance(value, tuple) else "plain"


def _plain(value: Any) -> Any:
    """``value`` as JSON keeps it: enums by value, tuples as lists, numpy scalars as Python."""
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
    for name, array in arrays.items():
        if not name.endswith(".present"):
            present = arrays.get(f"{name}.present", np.ones(n, dtype=bool))
            columns[name] = [array[i].copy() if present[i] else None for i in range(n)]
    if any(len(values) != n for values in columns.values()):
        raise ValueError(f"a transition column does not hold {n} values")
    return [Transition(**{name: values[i] for name, values in columns.items()}) for i in range(n)]
