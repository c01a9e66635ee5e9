"""The shared rollout buffer: what is retained (by human signal), its priorities, ageing,
capacity and the priority weights of the update."""

from __future__ import annotations

import pickle
from dataclasses import replace

import numpy as np
import pytest

from shared_autonomy.buffer import (
    BufferConfig,
    Retained,
    SharedRolloutBuffer,
    Signal,
    human_signals,
    priority_weights,
)
from shared_autonomy.errors import ConfigError
from shared_autonomy.transitions import Source, Transition


def sample(
    source: Source, step: int = 0, lh_step: int = 0, rating: int = 0, override: bool = False
) -> Transition:
    obs = np.zeros(3, dtype=np.float32)
    return Transition(
        obs=obs,
        mask=np.ones(4, bool),
        probs=np.full(4, 0.25),
        action=0,
        source=source,
        behaviour_prob=0.25,
        r1=0.0,
        r2=0.0,
        r3=0.0,
        r4=0.0,
        reward=0.0,
        next_obs=obs,
        terminated=False,
        truncated=False,
        lh_step=lh_step,
        step=step,
        rating=rating,
        override=override or source is Source.OVERRIDDEN,
    )


def test_signals_are_read_from_the_transition() -> None:
    assert human_signals(sample(Source.AUTONOMY)) == ()
    assert human_signals(sample(Source.SHFT, rating=1)) == (Signal.POSITIVE_RATING,)
    assert human_signals(sample(Source.NEXT_BEST, rating=-1)) == (Signal.NEGATIVE_RATING,)
    assert human_signals(sample(Source.OVERRIDDEN, rating=-1)) == (
        Signal.OVERRIDE,
        Signal.NEGATIVE_RATING,
    )
    assert human_signals(sample(Source.HUMAN)) == (Signal.EXPERT_ACTION,)
    # The override flag alone is an override, whatever the source field says.
    assert human_signals(sample(Source.AUTONOMY, override=True)) == (Signal.OVERRIDE,)


def test_retained_by_signal_with_targets_and_base_priorities() -> None:
    buffer = SharedRolloutBuffer()
    episode = [
        sample(Source.AUTONOMY, 0),  # neither rated nor overridden: leaves
        sample(Source.AUTONOMY, 1, rating=1),  # rated: kept
        sample(Source.SHFT, 2),  # unrated SHFT proposal: leaves
        sample(Source.OVERRIDDEN, 3, rating=-1),  # override (strongest) and a −1
        sample(Source.HUMAN, 4),  # expert action
        sample(Source.NEXT_BEST, 5, rating=-1),
    ]
    buffer.extend(episode)
    buffer.commit([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    assert buffer.episode == []
    assert [r.transition.step for r in buffer.retained] == [1, 3, 4, 5]
    assert [r.target for r in buffer.retained] == [2.0, 4.0, 5.0, 6.0]
    assert [r.signal for r in buffer.retained] == [
        Signal.POSITIVE_RATING,
        Signal.OVERRIDE,
        Signal.EXPERT_ACTION,
        Signal.NEGATIVE_RATING,
    ]
    np.testing.assert_allclose(buffer.priorities(), [0.3, 1.0, 1.0, 0.6])


def test_retention_does_not_depend_on_the_experiment() -> None:
    """The same transitions are retained alike whichever experiment recorded them (the
    experiment's name only reaches a transition through ``info``)."""
    episode = [
        sample(Source.AUTONOMY, 0),
        sample(Source.AUTONOMY, 1, rating=1),
        sample(Source.SHFT, 2, rating=-1),
        sample(Source.OVERRIDDEN, 3),
        sample(Source.HUMAN, 4),
    ]
    kept = []
    for name in ("EXP-1", "EXP-3", "EXP-5"):
        buffer = SharedRolloutBuffer()
        buffer.extend(replace(t, info={"experiment": name}) for t in episode)
        buffer.commit(np.zeros(len(episode)))
        kept.append([(r.transition.step, r.base, r.signal) for r in buffer.retained])
    assert kept[0] == kept[1] == kept[2]
    assert [step for step, _, _ in kept[0]] == [1, 2, 3, 4]


def test_ageing_and_expiry() -> None:
    buffer = SharedRolloutBuffer(BufferConfig(ageing=0.5, min_priority=0.2))
    buffer.add(sample(Source.HUMAN))
    buffer.add(sample(Source.SHFT, rating=-1))
    buffer.commit([0.0, 0.0])
    buffer.commit([])  # an episode with nothing: everything ages once
    np.testing.assert_allclose(buffer.priorities(), [0.5, 0.3])
    buffer.commit([])
    # human 0.25 stays (>= 0.2); the −1 rating 0.15 leaves
    assert [r.transition.source for r in buffer.retained] == [Source.HUMAN]
    buffer.commit([])
    assert buffer.retained == []


def test_default_lifetimes_in_updates() -> None:
    """Defaults: an override or expert action is re-used in 5 updates, a −1 rating in 4,
    a +1 rating in 3 (ageing 0.5, min_priority 0.05)."""
    lifetimes = {}
    for signal, t in [
        (Signal.OVERRIDE, sample(Source.OVERRIDDEN)),
        (Signal.EXPERT_ACTION, sample(Source.HUMAN)),
        (Signal.NEGATIVE_RATING, sample(Source.SHFT, rating=-1)),
        (Signal.POSITIVE_RATING, sample(Source.AUTONOMY, rating=1)),
    ]:
        buffer = SharedRolloutBuffer()
        buffer.commit([0.0], [t])
        reuses = 0
        while buffer.retained:
            reuses += 1  # the next update trains on it
            buffer.commit([])
        lifetimes[signal] = reuses
    assert lifetimes == {
        Signal.OVERRIDE: 5,
        Signal.EXPERT_ACTION: 5,
        Signal.NEGATIVE_RATING: 4,
        Signal.POSITIVE_RATING: 3,
    }


def test_capacity_evicts_lowest_priority_then_oldest() -> None:
    buffer = SharedRolloutBuffer(BufferConfig(capacity=3, ageing=0.9))
    buffer.extend([sample(Source.HUMAN, 0), sample(Source.SHFT, 1, rating=-1)])
    buffer.commit([0.0, 0.0])  # ages 0
    buffer.extend([sample(Source.HUMAN, 2), sample(Source.HUMAN, 3)])
    buffer.commit([0.0, 0.0])
    # priorities: old human 0.9, old −1 rating 0.54, new humans 1.0, 1.0 → the rating leaves
    assert [r.transition.step for r in buffer.retained] == [0, 2, 3]
    # Equal priorities: the oldest leaves.
    buffer = SharedRolloutBuffer(BufferConfig(capacity=2, ageing=1.0))
    buffer.commit([0.0, 0.0], [sample(Source.HUMAN, 0), sample(Source.HUMAN, 1)])
    buffer.commit([0.0], [sample(Source.HUMAN, 2)])
    assert [r.transition.step for r in buffer.retained] == [1, 2]


def paper_episode(lh_step: int, n: int = 30) -> list[Transition]:
    """30 protocol steps as a person answers them: mostly rated, two overrides, each
    followed by the person's own action."""
    out = []
    for k in range(n):
        if k in (5, 6, 20, 21):
            source = Source.OVERRIDDEN if k in (5, 20) else Source.HUMAN
            out.append(sample(source, k, lh_step, rating=-1 if source is Source.OVERRIDDEN else 0))
        elif k % 10 == 9:
            out.append(sample(Source.AUTONOMY, k, lh_step))  # not rated: leaves
        else:
            out.append(sample(Source.AUTONOMY, k, lh_step, rating=1 if k % 3 else -1))
    return out


def test_capacity_and_ageing_matter_at_the_papers_scale() -> None:
    """10 episodes of 30 steps at the defaults: the buffer fills by the third commit, every
    later commit evicts, and no sample outlives its age limit."""
    config = BufferConfig()
    buffer = SharedRolloutBuffer(config)
    sizes, evicted = [], []
    for episode in range(10):
        transitions = paper_episode(episode)
        before = len(buffer.retained)
        buffer.commit(np.zeros(len(transitions)), transitions)
        signalled = sum(config.base_of(t)[0] > 0 for t in transitions)
        sizes.append(len(buffer.retained))
        evicted.append(before + signalled - len(buffer.retained))
        ages = {r.age for r in buffer.retained}
        assert max(ages) <= 4  # 0.5⁵ · 1.0 < 0.05
        assert min(buffer.priorities()) >= config.min_priority
    assert signalled == 27
    assert sizes[2:] == [config.capacity] * 8
    assert all(n > 0 for n in evicted[2:])
    # Nothing of the first five episodes is left; the newest episode is kept in full.
    assert min(r.transition.lh_step for r in buffer.retained) >= 5
    assert sum(r.transition.lh_step == 9 for r in buffer.retained) == 27
    # The oldest survivors are the strongest signals: no +1 rating older than the age limit.
    for r in buffer.retained:
        if r.signal is Signal.POSITIVE_RATING:
            assert r.age <= 2


def test_priority_weights_are_normalised_priorities() -> None:
    buffer = SharedRolloutBuffer(BufferConfig(priority_exponent=0.5))
    buffer.commit([0.0, 0.0], [sample(Source.OVERRIDDEN, 0), sample(Source.SHFT, 1, rating=1)])
    buffer.commit([0.0], [sample(Source.AUTONOMY, 2, rating=-1)])
    # priorities: 0.5, 0.15, 0.6 → (p / 0.6) ** 0.5
    np.testing.assert_allclose(buffer.priority_weights(), np.sqrt([0.5 / 0.6, 0.25, 1.0]))
    flat = BufferConfig(priority_exponent=0.0)
    np.testing.assert_array_equal(priority_weights(buffer.retained, flat), np.ones(3))
    # Very old samples: the ratio survives where ageing ** age underflows.
    old = [
        Retained(sample(Source.HUMAN), 0.0, 1.0, age=2000),
        Retained(sample(Source.HUMAN), 0.0, 1.0, age=2001),
    ]
    np.testing.assert_allclose(priority_weights(old, BufferConfig(priority_exponent=1.0)), [1, 0.5])
    assert priority_weights([], BufferConfig()).shape == (0,)


def test_base_priority_is_configurable_by_signal_kind() -> None:
    config = BufferConfig(base_priority={"positive-rating": 0.0, Signal.NEGATIVE_RATING: 0.9})
    assert config.base_priority[Signal.POSITIVE_RATING] == 0.0
    assert config.base_priority[Signal.NEGATIVE_RATING] == 0.9
    assert config.base_priority[Signal.OVERRIDE] == 1.0  # not given: the default
    buffer = SharedRolloutBuffer(config)
    buffer.commit(
        [0.0, 0.0], [sample(Source.AUTONOMY, 0, rating=1), sample(Source.SHFT, 1, rating=-1)]
    )
    assert [r.transition.step for r in buffer.retained] == [1]


def test_non_finite_targets_are_not_kept_and_counts_are_checked() -> None:
    buffer = SharedRolloutBuffer()
    buffer.extend([sample(Source.HUMAN, 0), sample(Source.HUMAN, 1)])
    with pytest.raises(ConfigError, match="one return target per transition"):
        buffer.commit([0.0])
    buffer.commit([np.nan, 1.0])
    assert [r.transition.step for r in buffer.retained] == [1]


def test_buffer_pickles() -> None:
    buffer = SharedRolloutBuffer()
    buffer.commit([0.0, 1.0], [sample(Source.HUMAN, 0), sample(Source.SHFT, 1, rating=1)])
    copy = pickle.loads(pickle.dumps(buffer))
    assert copy.config == buffer.config
    assert [(r.signal, r.target) for r in copy.retained] == [
        (r.signal, r.target) for r in buffer.retained
    ]
    np.testing.assert_array_equal(copy.priority_weights(), buffer.priority_weights())


def test_settings_round_trip_through_json_and_a_restored_buffer_continues_the_same() -> None:
    import json

    config = BufferConfig(capacity=2, ageing=0.25, base_priority={"positive_rating": 0.5})
    assert BufferConfig.from_dict(json.loads(json.dumps(config.to_dict()))) == config
    buffer = SharedRolloutBuffer(config)
    buffer.commit([0.0, 1.0], [sample(Source.HUMAN, 0), sample(Source.SHFT, 1, rating=1)])
    buffer.add(sample(Source.AUTONOMY, 2))
    copy = SharedRolloutBuffer.restore(
        config,
        buffer.episode,
        [replace(r) for r in buffer.retained],
        buffer.counter,
    )
    assert copy.counter == buffer.counter == 2 and copy.episode == buffer.episode
    later = [sample(Source.OVERRIDDEN, 3, override=True), sample(Source.HUMAN, 4)]
    for b in (buffer, copy):
        b.commit([2.0, 3.0], later)
    assert [(r.order, r.age, r.target) for r in copy.retained] == [
        (r.order, r.age, r.target) for r in buffer.retained
    ]
    np.testing.assert_array_equal(copy.priority_weights(), buffer.priority_weights())


def test_config_errors_name_the_field() -> None:
    with pytest.raises(ConfigError, match="ageing"):
        BufferConfig(ageing=0.0)
    with pytest.raises(ConfigError, match="priority_exponent"):
        BufferConfig(priority_exponent=-1.0)
    with pytest.raises(ConfigError, match="capacity"):
        BufferConfig(capacity=2.5)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"'autonomy'.*never retained"):
        BufferConfig(base_priority={"autonomy": 1.0})  # type: ignore[dict-item]
    with pytest.raises(ConfigError, match=r"base_priority\['override'\] = -1"):
        BufferConfig(base_priority={Signal.OVERRIDE: -1.0})
    with pytest.raises(ConfigError, match="must be a number"):
        BufferConfig(base_priority={Signal.OVERRIDE: "high"})  # type: ignore[dict-item]
    with pytest.raises(ConfigError, match="Transition"):
        SharedRolloutBuffer().add("not a transition")  # type: ignore[arg-type]
