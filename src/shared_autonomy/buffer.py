"""Block X, the priority shared rollout buffer sRB (paper §3.2, §3.3, Algorithm 1 line 15).

The buffer holds the protocol's :class:`~shared_autonomy.transitions.Transition` records in
two parts:

- the **current episode**, in protocol order (:meth:`SharedRolloutBuffer.add`); the shared
  PPO trains on all of it after the episode (one long-horizon step);
- the **retained** samples of earlier episodes. PPO is on-policy, but the paper treats the
  human as an expert and keeps what the human said about its actions in a *priority* buffer.
  After each update (:meth:`SharedRolloutBuffer.commit`) the episode's samples that carry a
  human signal are retained with their return target; the others leave (they were
  on-policy for the policy that has just changed).

What is retained: the human signal a sample carries
    Retention depends only on what the person did about a sample, read from the
    transition's own fields (:func:`human_signals`), never on which experiment or which part
    of the autonomy produced it. The kinds (:class:`Signal`) and their base priorities
    (``BufferConfig.base_priority``):

    - ``override`` 1.0 — the person stopped the action (``override``, source ``overridden``):
      the most explicit "not this", paid for with effort;
    - ``expert_action`` 1.0 — the person's own direct action was executed (source
      ``human``): the paper's expert sample, the action the policy should have proposed;
    - ``negative_rating`` 0.6 — a −1 rating without an override: a correction the person did
      not pay for, weaker evidence than an override;
    - ``positive_rating`` 0.3 — a +1 rating: it confirms what the policy already proposed
      (its own likely action, which fresh on-policy data keeps teaching), so it is kept
      briefly, as an anchor against drifting away from what the person approved.

    Ratings count in every experiment (``rating`` is recorded whether or not R3 is in
    the reward). A sample with several signals takes its strongest; a sample with none (an
    autonomy proposal the person neither rated nor overrode) is not retained. A kind with
    base priority 0 is not retained either.

Priority, ageing and capacity
    A retained sample has priority ``p = base · ageing ** age``, ``age`` = updates since its
    own (0 in the first update that re-uses it). Defaults: ``ageing`` 0.5 and
    ``min_priority`` 0.05, so an override or expert sample is re-used in the 5 updates after
    its own (``0.5⁴ = 0.0625`` stays, ``0.5⁵`` leaves), a −1 rating in 4, a +1 rating in 3.
    PPO is on-policy: after a few updates a sample's behaviour probability is far from the
    current policy (its truncated importance weight cuts it down or is noise), and the
    person's recent intent is what the policy has to follow. ``capacity`` 75 is two and a
    half episodes of the paper's ~30 rated protocol steps: at 10 episodes the buffer fills
    by the third update, and from then on each commit evicts, lowest priority first (the
    oldest among equals): the newest episodes stay in full, older ones only by their
    strongest signals (overrides, expert actions, −1 ratings), and ageing removes whatever
    capacity left.

How priority enters the update
    :meth:`SharedRolloutBuffer.priority_weights` gives each retained sample the weight
    ``u_i = (p_i / max_j p_j) ** α`` (``α = priority_exponent``, 0.6), the normalised
    priorities of prioritized experience replay (Schaul et al. 2016, arXiv:1511.05952, its
    α and its ``1 / max`` normalisation, so weights only scale the update down). The shared
    PPO multiplies a re-used sample's surrogate and value regression by ``u_i``, as
    PTR-PPO (Liang et al. 2021, arXiv:2112.03798) replays trajectories of old policies by
    priority under truncated importance weights (see :mod:`shared_autonomy.sppo`). Both
    papers *sample* by priority; here every sample is used in every epoch (minibatches of 5
    over a few dozen samples), so a weight is the expectation of that sampling without its
    variance. The weighted loss is the prioritised objective itself: PER's β-correction
    back towards uniform replay would undo it and is not applied (β = 0).
    ``α = 0`` gives ``u = 1``: every retained sample counts fully, priority only decides
    eviction. The weights are relative: the strongest retained sample has ``u = 1`` whatever
    its age, so ageing lowers a sample's pull against younger or stronger ones (a sample
    retained alone keeps ``u = 1`` until it leaves).

>>> import numpy as np
>>> from shared_autonomy.transitions import Source, Transition
>>> def sample(source, step, rating=0):
...     obs = np.zeros(3, dtype=np.float32)
...     return Transition(obs=obs, mask=np.ones(4, bool), probs=np.full(4, 0.25), action=0,
...                       source=source, behaviour_prob=0.25, r1=0.0, r2=0.0, r3=0.0, r4=0.0,
...                       reward=0.0, next_obs=obs, terminated=False, truncated=False,
...                       step=step, rating=rating, override=source is Source.OVERRIDDEN)
>>> buffer = SharedRolloutBuffer()
>>> buffer.extend([sample(Source.AUTONOMY, 0), sample(Source.AUTONOMY, 1, rating=1),
...                sample(Source.OVERRIDDEN, 2, rating=-1), sample(Source.HUMAN, 3)])
>>> buffer.commit(np.zeros(4))
>>> [(r.transition.step, r.signal.value) for r in buffer.retained], len(buffer.episode)
([(1, 'positive_rating'), (2, 'override'), (3, 'expert_action')], 0)
>>> buffer.priority_weights().round(3).tolist()      # (0.3 / 1) ** 0.6, 1, 1
[0.486, 1.0, 1.0]
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from numbers import Real
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shared_autonomy.errors import ConfigError
from shared_autonomy.transitions import Source, Transition


class Signal(StrEnum):
    """The kind of human signal a sample carries (keys of ``BufferConfig.base_priority``)."""

    OVERRIDE = "override"
    """The person overrode the action (``Transition.override``, source ``overridden``)."""
    EXPERT_ACTION = "expert_action"
    """The person's direct action, executed (source ``human``)."""
    NEGATIVE_RATING = "negative_rating"
    """``Transition.rating`` = −1."""
    POSITIVE_RATING = "positive_rating"
    """``Transition.rating`` = +1."""

    @classmethod
    def parse(cls, text: str) -> Signal:
        try:
            return cls(str(text).strip().lower().replace("-", "_"))
        except ValueError:
            raise ConfigError(
                f"BufferConfig.base_priority: unknown signal kind {text!r}; use one of "
                f"{', '.join(s.value for s in cls)} (a sample without a human signal is "
                "never retained)"
            ) from None


def human_signals(transition: Transition) -> tuple[Signal, ...]:
    """Every human signal ``transition`` carries (empty: nothing the person said about it)."""
    found: list[Signal] = []
    if transition.override or transition.source is Source.OVERRIDDEN:
        found.append(Signal.OVERRIDE)
    if transition.source is Source.HUMAN:
        found.append(Signal.EXPERT_ACTION)
    if transition.rating < 0:
        found.append(Signal.NEGATIVE_RATING)
    elif transition.rating > 0:
        found.append(Signal.POSITIVE_RATING)
    return tuple(found)


def _may_signal(transition: Transition) -> bool:
    """False only for a transition that carries no human signal (a quick look, for the
    many steps the person neither rated nor overrode; :func:`human_signals` decides)."""
    return bool(
        transition.override
        or transition.rating != 0
        or transition.source is Source.HUMAN
        or transition.source is Source.OVERRIDDEN
    )


_DEFAULT_BASE = {
    Signal.OVERRIDE: 1.0,
    Signal.EXPERT_ACTION: 1.0,
    Signal.NEGATIVE_RATING: 0.6,
    Signal.POSITIVE_RATING: 0.3,
}


@dataclass(frozen=True)
class BufferConfig:
    """Retention rule and priority weighting of the shared rollout buffer (see the module
    docstring for why these defaults)."""

    capacity: int = 75
    """Most samples kept across updates (about 2.5 episodes of ~30 rated steps)."""
    ageing: float = 0.5
    """Priority factor applied at every update a sample survives (1 = never ages)."""
    min_priority: float = 0.05
    """Samples whose priority falls below this leave the buffer."""
    priority_exponent: float = 0.6
    """PER's α: a re-used sample weighs ``(p / max p) ** α`` in the update (0 = all 1)."""
    base_priority: Mapping[Signal, float] = field(default_factory=lambda: dict(_DEFAULT_BASE))
    """Priority of a fresh sample by the human signal it carries; kinds not given keep
    their default, 0 means "not retained"."""

    def __post_init__(self) -> None:
        if isinstance(self.capacity, bool) or not isinstance(self.capacity, int):
            raise ConfigError(f"BufferConfig.capacity = {self.capacity!r} must be an integer")
        if self.capacity < 0:
            raise ConfigError(
                f"BufferConfig.capacity = {self.capacity} must be >= 0 (0 retains nothing)"
            )
        if not (0.0 < self.ageing <= 1.0):
            raise ConfigError(
                f"BufferConfig.ageing = {self.ageing} must be in (0, 1] (1 = never ages)"
            )
        if not (math.isfinite(self.min_priority) and self.min_priority >= 0.0):
            raise ConfigError(f"BufferConfig.min_priority = {self.min_priority} must be >= 0")
        if not (math.isfinite(self.priority_exponent) and self.priority_exponent >= 0.0):
            raise ConfigError(
                f"BufferConfig.priority_exponent = {self.priority_exponent} must be a finite "
                "number >= 0 (0: priority does not weight the update)"
            )
        if not isinstance(self.base_priority, Mapping):
            raise ConfigError(
                f"BufferConfig.base_priority = {self.base_priority!r} must map signal kinds "
                f"({', '.join(s.value for s in Signal)}) to priorities"
            )
        base = dict(_DEFAULT_BASE)
        for key, value in self.base_priority.items():
            kind = Signal.parse(key)
            if isinstance(value, bool) or not isinstance(value, Real):
                raise ConfigError(
                    f"BufferConfig.base_priority[{kind.value!r}] = {value!r} must be a number"
                )
            if not (math.isfinite(value) and value >= 0):
                raise ConfigError(
                    f"BufferConfig.base_priority[{kind.value!r}] = {value} must be >= 0 "
                    "(0: samples of this kind are not retained)"
                )
            base[kind] = float(value)
        object.__setattr__(self, "base_priority", base)

    def to_dict(self) -> dict[str, Any]:
        """The settings as JSON-able values (signal kinds by name)."""
        return {
            "capacity": self.capacity,
            "ageing": self.ageing,
            "min_priority": self.min_priority,
            "priority_exponent": self.priority_exponent,
            "base_priority": {kind.value: value for kind, value in self.base_priority.items()},
        }

    @staticmethod
    def from_dict(data: Mapping[str, Any]) -> BufferConfig:
        """The settings :meth:`to_dict` wrote."""
        base = {Signal.parse(k): float(v) for k, v in data["base_priority"].items()}
        return BufferConfig(**{**data, "base_priority": base})

    def base_of(self, transition: Transition) -> tuple[float, Signal | None]:
        """Base priority of ``transition`` and the signal giving it (its strongest);
        ``(0.0, None)`` when it carries no retained signal."""
        best: tuple[float, Signal | None] = (0.0, None)
        for kind in human_signals(transition):
            value = self.base_priority.get(kind, 0.0)
            if value > best[0]:
                best = (value, kind)
        return best


@dataclass(eq=False)
class Retained:
    """A sample kept across updates for the human signal it carries."""

    transition: Transition
    target: float
    """Return target (the λ-return computed when its episode was trained on)."""
    base: float
    """Priority at collection (``BufferConfig.base_priority`` of its strongest signal)."""
    age: int = 0
    """Updates survived since collection."""
    order: int = 0
    """Insertion counter (older samples have smaller values)."""
    signal: Signal | None = None
    """The human signal that gave :attr:`base`."""

    def priority(self, ageing: float) -> float:
        return self.base * ageing**self.age


def priority_weights(retained: Sequence[Retained], config: BufferConfig) -> NDArray[np.float64]:
    """``(p_i / max_j p_j) ** α`` for each retained sample (computed in logs: an old
    sample's ``ageing ** age`` may underflow, its ratio to the newest does not)."""
    if not retained:
        return np.zeros(0)
    if config.priority_exponent == 0.0:
        return np.ones(len(retained))
    log_ageing = math.log(config.ageing)
    log_p = np.array(
        [math.log(r.base) + r.age * log_ageing if r.base > 0 else -math.inf for r in retained]
    )
    top = float(log_p.max())
    if not math.isfinite(top):  # every priority is 0: nothing to prefer
        return np.zeros(len(retained))
    return np.exp(config.priority_exponent * (log_p - top))


class SharedRolloutBuffer:
    """The sRB: the current episode plus the samples retained for their human signal."""

    def __init__(self, config: BufferConfig | None = None) -> None:
        self.config = config if config is not None else BufferConfig()
        self.episode: list[Transition] = []
        """Transitions of the current episode, in protocol order."""
        self.retained: list[Retained] = []
        """Human-signalled samples of earlier episodes, oldest first."""
        self._counter = 0

    def __len__(self) -> int:
        return len(self.episode) + len(self.retained)

    @property
    def counter(self) -> int:
        """Samples retained so far: the :attr:`Retained.order` the next one gets."""
        return self._counter

    @classmethod
    def restore(
        cls,
        config: BufferConfig,
        episode: Sequence[Transition],
        retained: Sequence[Retained],
        counter: int,
    ) -> SharedRolloutBuffer:
        """A buffer holding exactly ``episode`` and ``retained`` (a resumed study's)."""
        buffer = cls(config)
        buffer.episode = list(episode)
        buffer.retained = list(retained)
        buffer._counter = int(counter)
        return buffer

    def add(self, transition: Transition) -> None:
        """Append one protocol step to the current episode."""
        if not isinstance(transition, Transition):
            raise ConfigError(
                f"SharedRolloutBuffer.add takes a Transition, got {type(transition).__name__}"
            )
        self.episode.append(transition)

    def extend(self, transitions: Iterable[Transition]) -> None:
        for transition in transitions:
            self.add(transition)

    def commit(
        self,
        targets: NDArray[np.float64] | Sequence[float],
        episode: Sequence[Transition] | None = None,
    ) -> None:
        """End the long-horizon step: age the retained samples, keep the episode's samples
        that carry a human signal with their return ``targets``, drop the others, evict.

        ``episode`` defaults to the buffer's current episode; the current episode is cleared
        either way. Samples whose target, reward or behaviour probability is not finite are
        not kept (a NaN kept would reject every update until it aged out).
        """
        transitions = list(self.episode if episode is None else episode)
        targets = np.asarray(targets, dtype=np.float64)
        if targets.shape != (len(transitions),):
            raise ConfigError(
                f"commit: {targets.shape[0] if targets.ndim else 0} targets for "
                f"{len(transitions)} transitions; give one return target per transition"
            )
        for item in self.retained:
            item.age += 1
        for transition, target in zip(transitions, targets.tolist(), strict=True):
            if not _may_signal(transition):
                continue
            base, signal = self.config.base_of(transition)
            finite = math.isfinite(target) and math.isfinite(float(transition.reward))
            if base <= 0.0 or not finite or not math.isfinite(float(transition.behaviour_prob)):
                continue
            self.retained.append(
                Retained(transition, float(target), base, order=self._counter, signal=signal)
            )
            self._counter += 1
        self._evict()
        self.episode = []

    def discard_episode(self) -> None:
        """Forget the current episode without retaining anything from it."""
        self.episode = []

    def clear(self) -> None:
        self.episode = []
        self.retained = []

    def priorities(self) -> NDArray[np.float64]:
        """Current priority of every retained sample (same order as :attr:`retained`)."""
        return np.array([r.priority(self.config.ageing) for r in self.retained])

    def priority_weights(self) -> NDArray[np.float64]:
        """Weight of every retained sample in the next update (see :func:`priority_weights`)."""
        return priority_weights(self.retained, self.config)

    def _evict(self) -> None:
        ageing, floor = self.config.ageing, self.config.min_priority
        kept = [(p, r) for r in self.retained if (p := r.priority(ageing)) >= floor]
        if len(kept) > self.config.capacity:
            # Highest priority first, newest first among equals; then back to age order.
            kept.sort(key=lambda pr: (-pr[0], -pr[1].order))
            kept = sorted(kept[: self.config.capacity], key=lambda pr: pr[1].order)
        self.retained = [r for _, r in kept]
