"""``route`` learns the person's route habit across a run's episodes: what it learned is resumed
with the run, and unlearned with a step the session rolls back or an episode replayed."""

from __future__ import annotations

import sqlite3
from contextlib import closing
from pathlib import Path
from typing import Any

import pytest

from shared_autonomy.arbitration import learned_of, make_arbitration, restore_learned
from shared_autonomy.channels import EXPERIMENTS, SignalRefused, Signals
from shared_autonomy.env import FellerBuncherEnv
from shared_autonomy.errors import ConfigError
from shared_autonomy.operators.base import EpisodeInterrupted, EpisodeStart, Operator, Prompt
from shared_autonomy.operators.scripted import ScriptedOperator
from shared_autonomy.policy import load_base_policy
from shared_autonomy.session import Session
from shared_autonomy.store import StudyStore
from shared_autonomy.store.checkpoint import RunState
from shared_autonomy.study import StudyConfig, execute_run, prepare_study

EPISODES = 6


class _Stop(Exception):
    pass


def _config(experiment: str = "EXP-5:route") -> StudyConfig:
    return StudyConfig(experiments=(experiment,), participants=1, episodes=EPISODES, seed=0)


def _episodes(db: Path) -> list[tuple[Any, ...]]:
    columns = "lh_step, satisfaction, override_rate, episode_length, n_direct, status"
    with closing(sqlite3.connect(db)) as con:
        return con.execute(f"SELECT {columns} FROM episode ORDER BY lh_step").fetchall()


def _saved(db: Path) -> tuple[int, bytes, bytes]:
    store = StudyStore(db)
    try:
        saved = store.last_state(1)
    finally:
        store.close()
    assert saved is not None
    return saved


def _state(db: Path) -> RunState:
    _, state, policy = _saved(db)
    return RunState.from_bytes(state, policy=policy)


def _run(db: Path, stop_after: int | None = None, config: StudyConfig | None = None) -> None:
    store, _, specs = prepare_study(config or _config(), db)
    store.close()

    def stop(lh_step: int) -> None:
        if lh_step == stop_after:
            raise _Stop

    try:
        execute_run(specs[0], on_episode=stop)
    except _Stop:
        execute_run(specs[0])  # the rerun resumes from the last checkpoint


def test_a_resumed_route_run_equals_the_uninterrupted_one(tmp_path: Path) -> None:
    whole, resumed = tmp_path / "whole.sqlite", tmp_path / "resumed.sqlite"
    _run(whole)
    _run(resumed, stop_after=2)
    assert _episodes(resumed) == _episodes(whole)
    learned = _state(whole).learned
    assert learned == _state(resumed).learned
    assert learned["slews"] + learned["reaches"] > 2.0  # it counted direct actions


def test_a_rule_that_learns_nothing_keeps_its_state_as_before(tmp_path: Path) -> None:
    db = tmp_path / "study.sqlite"
    _run(db, config=_config("EXP-5:hindsight"))
    assert _state(db).learned == {}
    assert b'"arbitration"' not in _saved(db)[1]  # no new header entry: the bytes as before


def _route_session(operator: Operator) -> tuple[Session, Any]:
    policy = load_base_policy("paper")
    env = FellerBuncherEnv(encoder=str(policy.encoder_name))
    route = make_arbitration("route", env.layout)
    return Session(env, policy, operator, EXPERIMENTS["EXP-5"], arbitration=route), route


def test_a_refused_step_and_a_decision_leave_the_habit_as_it_was() -> None:
    # Plan start: L (approaches [1, 1] along both axes: counted); then a direct action at the
    # proposal, which the protocol refuses; the retried step counts L once.
    operator = ScriptedOperator(
        [
            Signals(direct_action=0),
            Signals(direct_action=2),
            Signals(direct_action=0),
            Signals(rating=1),
        ]
    )
    session, route = _route_session(operator)
    session.reset(seed=0)
    with pytest.raises(SignalRefused):
        session.step()
    assert route.learned() == {"slews": 1.0, "reaches": 1.0}
    session.decide(human=0)
    assert route.learned() == {"slews": 1.0, "reaches": 1.0}
    session.step()
    assert route.learned() == {"slews": 2.0, "reaches": 1.0}


class _Watching:
    """``route``, noting every direct action it is shown."""

    def __init__(self, route: Any) -> None:
        self.route, self.name, self.inference, self.seen = route, route.name, None, []

    def observe(self, situation: Any) -> None:
        self.seen.append((situation.cell, situation.human_action))
        self.route.observe(situation)

    def arbitrate(self, situation: Any) -> Any:
        return self.route.arbitrate(situation)

    def learned(self) -> dict[str, float]:
        return dict(self.route.learned())

    def restore(self, learned: Any) -> None:
        self.route.restore(learned)


def test_a_direct_action_after_an_override_is_observed_too() -> None:
    """The route habit counts every direct action, not only those at a plan's start (in EXP-3
    and EXP-5 it learned nothing from the ones given after an override)."""
    operator = ScriptedOperator(
        [Signals(direct_action=0), Signals(override=True), Signals(direct_action=2)]
    )
    policy = load_base_policy("paper")
    env = FellerBuncherEnv(encoder=str(policy.encoder_name))
    watching = _Watching(make_arbitration("route", env.layout))
    session = Session(env, policy, operator, EXPERIMENTS["EXP-5"], arbitration=watching)
    session.reset(seed=0)
    session.step()
    assert watching.seen == [((0, 0), 0), ((0, 0), 2)]  # the plan's start, after the override


class _ReplaysOnce:
    """The simulated participant, whose experimenter replays LH step 1 at its 5th prompt."""

    def __init__(self, inner: Operator, replay: bool) -> None:
        self.inner, self.replay, self.prompts, self.lh_step = inner, replay, 0, 0

    def begin_episode(self, start: EpisodeStart) -> None:
        self.lh_step, self.prompts = start.lh_step, 0
        self.inner.begin_episode(start)

    def respond(self, prompt: Prompt) -> Signals:
        self.prompts += 1
        if self.replay and self.lh_step == 1 and self.prompts == 5:
            self.replay = False
            raise EpisodeInterrupted("replay")
        return self.inner.respond(prompt)

    def end_episode(self, success: bool) -> None:
        self.inner.end_episode(success)


def test_a_replayed_episode_is_learned_once(tmp_path: Path) -> None:
    results = []
    for label, replays in (("plain", False), ("replayed", True)):
        db = tmp_path / f"{label}.sqlite"
        store, _, specs = prepare_study(_config(), db)
        store.close()
        operator = _ReplaysOnce(specs[0].participant.operator(), replays)
        execute_run(specs[0], operator=operator)  # type: ignore[arg-type]
        assert not operator.replay  # the replay happened
        results.append((_episodes(db), _state(db).learned))
    assert results[0] == results[1]


def test_restoring_a_learned_state_checks_it() -> None:
    route = make_arbitration("route", FellerBuncherEnv().layout)
    restore_learned(route, {})  # a fresh run's, or a state written before it was kept
    assert learned_of(route) == {"slews": 1.0, "reaches": 1.0}
    with pytest.raises(ConfigError, match="route's learned state"):
        restore_learned(route, {"slews": 0.0, "reaches": 1.0})
    with pytest.raises(ConfigError, match="learns nothing"):
        restore_learned(make_arbitration("hindsight", FellerBuncherEnv().layout), {"x": 1.0})
    assert learned_of(make_arbitration("blend", FellerBuncherEnv().layout)) == {}
