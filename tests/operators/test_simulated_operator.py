"""Simulated participants: exact behaviour without noise, experiment independence, populations."""

from __future__ import annotations

import itertools
import sqlite3
from contextlib import closing
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from shared_autonomy.channels import EXPERIMENTS, Allowed, Moment, Prompt, WorldView
from shared_autonomy.env import Action, FellerBuncherEnv
from shared_autonomy.errors import ConfigError
from shared_autonomy.operators import (
    EpisodeStart,
    OperatorParams,
    PopulationConfig,
    SimulatedOperator,
    draw_population,
)
from shared_autonomy.session import Session, UniformPolicy
from shared_autonomy.transitions import Source

OBJECTS = ((1, 1), (1, 0), (1, 4))
EXACT = OperatorParams(feedback_noise=0.0, mistake_rate=0.0, goal_change_rate=0.0)


def _world(cell: tuple[int, int], carried: int = 0, standing=OBJECTS) -> WorldView:  # type: ignore[no-untyped-def]
    goals = ((0, -2),) if carried else tuple(standing)
    mask = (True, True, cell[0] < 3, cell[0] > 0)
    return WorldView(cell, carried, 1, tuple(standing), (0, -2), goals, mask)


def _operator(
    params: OperatorParams = EXACT, order: tuple[int, ...] = (2, 0, 1), experiment: str = "EXP-3"
) -> SimulatedOperator:
    op = SimulatedOperator(replace(params, order=order), seed=1)
    op.begin_episode(EpisodeStart(experiment, 0, 0, OBJECTS, (0, -2)))
    return op


def _proposal(world: WorldView, action: int, experiment: str = "EXP-3") -> Prompt:
    return Prompt(Moment.PROPOSAL, Allowed(True, True), world, experiment, 0, 0, proposal=action)


def _distance(a: tuple[int, int], b: tuple[int, int]) -> int:
    return abs(a[0] - b[0]) + abs(a[1] - b[1])


def test_goal_follows_the_preferred_order_then_storage() -> None:
    op = _operator(order=(2, 0, 1))
    assert op.current_goal(_world((0, 0))) == (1, 4)
    assert op.current_goal(_world((0, 0), standing=((1, 1), (1, 0)))) == (1, 1)
    assert op.current_goal(_world((1, 0), carried=1)) == (0, -2)


def test_own_action_follows_the_route_style_and_avoids_other_objects() -> None:
    slew = _operator(replace(EXACT, arc_first=True))
    reach = _operator(replace(EXACT, arc_first=False))
    assert slew.own_action(_world((3, 0)), (1, 4)) == Action.L  # along the ring first
    assert reach.own_action(_world((3, 0)), (1, 4)) == Action.B  # in first
    # From [0, 0] toward [1, 4], F would grab the tree at [1, 0]: both styles slew.
    assert reach.own_action(_world((0, 0)), (1, 4)) == Action.L
    assert slew.own_action(_world((1, 4)), (1, 4)) is None


@pytest.mark.parametrize("leniency", [0.0, 1.0])
def test_zero_noise_ratings_are_exact_for_every_cell_and_action(leniency: float) -> None:
    params = replace(EXACT, leniency=leniency, override_propensity=1.0)
    for r, theta, carried in itertools.product(range(4), range(-3, 7), (0, 1)):
        op = _operator(params)  # a fresh plan each time: no loop memory
        world = _world((r, theta), carried)
        goal = op.current_goal(world)
        own = op.own_action(world, goal)
        if own is not None:  # the person's own step never grabs another object
            dr, dt = Action(own).delta
            assert carried or (r + dr, theta + dt) not in set(OBJECTS) - {goal}
        for action in Action:
            if not world.mask[action]:
                continue
            dr, dt = action.delta
            there = (r + dr, theta + dt)
            approaches = _distance(there, goal) < _distance((r, theta), goal)
            grabs_other = not carried and there in OBJECTS and there != goal
            expected = 1 if action == own or (approaches and not grabs_other and leniency) else -1
            signals = op.respond(_proposal(world, int(action)))
            assert signals.rating == expected, (world.cell, carried, action)
            assert signals.override == (expected < 0)


def test_grabbing_another_object_is_a_minus_one_however_lenient() -> None:
    op = _operator(replace(EXACT, leniency=1.0, override_propensity=0.0))
    # heading for [1, 4]: F from [0, 0] approaches it but grabs the tree at [1, 0]
    assert op.respond(_proposal(_world((0, 0)), int(Action.F))).rating == -1
    # Heading for [1, 0] from [1, 2], the only shortest step (L) grabs the tree at [1, 1]: the
    # person's way is a detour, and L is a −1 (it was taken for their own action, a +1).
    op = _operator(replace(EXACT, leniency=1.0, override_propensity=0.0), order=(1, 0, 2))
    assert op.own_action(_world((1, 2)), (1, 0)) is None
    assert op.respond(_proposal(_world((1, 2)), int(Action.L))).rating == -1


def test_override_is_a_separate_decision_with_its_own_propensity() -> None:
    op = _operator(replace(EXACT, leniency=0.0, override_propensity=0.3), order=(1, 0, 2))
    away = _proposal(_world((2, 5)), int(Action.L))
    overrides = []
    for k in range(4000):
        op.begin_episode(EpisodeStart("EXP-1", 0, k, OBJECTS, (0, -2)))
        signals = op.respond(away)
        assert signals.rating == -1
        overrides.append(signals.override)
    assert np.mean(overrides) == pytest.approx(0.3, abs=0.03)


def test_a_repeated_disliked_proposal_in_one_plan_is_always_overridden() -> None:
    op = _operator(replace(EXACT, leniency=0.0, override_propensity=0.0))
    away = _proposal(_world((0, 0)), int(Action.R))
    assert op.respond(away).override is False
    assert op.respond(away).override is True  # the robot is looping: the person steps in


def test_the_trip_to_storage_is_a_new_plan() -> None:
    """A proposal seen on the way to an object is not a repeat on the way to storage (with a
    hand of one, the grab did not start a new plan, and the first such proposal was overridden
    for sure)."""
    op = _operator(replace(EXACT, leniency=0.0, override_propensity=0.0), order=(0, 1, 2))
    assert op.respond(_proposal(_world((0, 0)), int(Action.F))).override is False
    carrying = _world((0, 0), carried=1, standing=((1, 0), (1, 4)))
    assert op.respond(_proposal(carrying, int(Action.F))).override is False
    assert op.respond(_proposal(carrying, int(Action.F))).override is True  # now a repeat


def test_leniency_is_the_share_of_plus_ones_for_approaching_non_own_actions() -> None:
    op = _operator(replace(EXACT, leniency=0.35, override_propensity=0.0), order=(1, 0, 2))
    # at [3, 3] heading for [1, 0], an arc-first person slews (R); B also approaches
    prompt = _proposal(_world((3, 3)), int(Action.B))
    ratings = []
    for k in range(4000):
        op.begin_episode(EpisodeStart("EXP-1", 0, k, OBJECTS, (0, -2)))
        ratings.append(op.respond(prompt).rating)
    assert np.mean(np.array(ratings) > 0) == pytest.approx(0.35, abs=0.03)


def test_answers_never_depend_on_the_experiments_name() -> None:
    person = draw_population(1, n_objects=3, seed=3)[0]
    prompts = [(_world((0, 0)), a) for a in (Action.L, Action.R, Action.F)] + [
        (_world((2, 2), standing=((1, 1), (1, 4))), a) for a in Action
    ]
    answers = []
    for name in ("EXP-1", "EXP-5"):
        op = person.operator()
        op.begin_episode(EpisodeStart(name, 1, 11, OBJECTS, (0, -2)))
        seen = [op.respond(_proposal(world, int(a), name)) for world, a in prompts if world.mask[a]]
        open_window = Prompt(Moment.PLAN_START, Allowed(direct=True), _world((0, 0)), name, 1, 0)
        seen.append(op.respond(open_window))
        answers.append(seen)
    assert answers[0] == answers[1]


def test_direct_actions_only_in_open_windows_and_toward_the_goal() -> None:
    op = _operator()
    world = _world((0, -2))
    closed = Prompt(Moment.PLAN_START, Allowed(), world, "EXP-3", 0, 0)
    assert op.respond(closed).direct_action is None
    opened = Prompt(Moment.PLAN_START, Allowed(direct=True), world, "EXP-4", 0, 0)
    picks = [op.respond(opened).direct_action for _ in range(200)]
    assert set(picks) <= {int(Action.L), int(Action.F)}  # the two moves toward (1, 4)
    assert picks.count(int(Action.L)) > picks.count(int(Action.F))  # its own route: slew first


def test_same_seed_same_people_and_orders_cover_all_permutations() -> None:
    a = draw_population(10, n_objects=3, seed=4)
    assert a == draw_population(10, n_objects=3, seed=4)
    assert a != draw_population(10, n_objects=3, seed=5)
    people = draw_population(200, n_objects=3, seed=0)
    assert len({p.params.order for p in people}) == 6  # uniform over all 3! orders
    share = PopulationConfig().arc_first_share
    assert abs(np.mean([p.params.arc_first for p in people]) - share) < 0.1
    low, high = PopulationConfig().leniency
    assert all(low <= p.params.leniency <= high for p in people)


def test_bad_parameters_name_the_field() -> None:
    with pytest.raises(ConfigError, match=r"'feedback_noise' = 1\.5"):
        OperatorParams(feedback_noise=1.5)
    with pytest.raises(ConfigError, match="'leniency'"):
        OperatorParams(leniency=-0.1)
    with pytest.raises(ConfigError, match="'order'"):
        OperatorParams(order=(0, 0, 1))
    with pytest.raises(ConfigError, match="'arc_first'"):
        OperatorParams(arc_first="yes")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="outside an episode"):
        SimulatedOperator().respond(_proposal(_world((0, 0)), 0))
    with pytest.raises(ConfigError, match=r"'leniency' = \[0\.6, 0\.2\]"):
        PopulationConfig(leniency=(0.6, 0.2))
    with pytest.raises(ConfigError, match="'override_propensity'"):
        PopulationConfig(override_propensity=("a", 1))  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="'arc_first_share'"):
        PopulationConfig(arc_first_share=2.0)


def test_a_strict_overrider_never_lets_a_disliked_move_run() -> None:
    person = draw_population(1, n_objects=3, seed=0)[0]
    params = replace(
        person.params,
        feedback_noise=0.0,
        mistake_rate=0.0,
        goal_change_rate=0.0,
        leniency=1.0,
        override_propensity=1.0,
    )
    session = Session(
        FellerBuncherEnv(), UniformPolicy(), SimulatedOperator(params), EXPERIMENTS["EXP-1"]
    )
    result = session.run_episode(seed=0)
    assert result.terminated
    executed = [t for t in result.transitions if t.source is not Source.OVERRIDDEN]
    assert all(t.rating == 1 for t in executed)
    assert all(t.rating == -1 for t in result.transitions if t.override)


def test_route_style_decides_satisfaction_with_the_shipped_pi0() -> None:
    """The known answer behind the calibration's default lever (calibration.targets): on the
    shipped π0's EXP-1 episode, a strict person (no leniency, overrides, slips or goal changes)
    who slews first rates 0.70–0.75 of its actions +1 and one who reaches first 0.25–0.30,
    whatever their object order."""
    from shared_autonomy.policy.shipped import load_base_policy

    policy = load_base_policy("paper")
    env = FellerBuncherEnv(layout="paper", encoder=policy.encoder_name)
    strict = replace(EXACT, leniency=0.0, override_propensity=0.0)
    shares: dict[bool, list[float]] = {True: [], False: []}
    for order, arc_first in itertools.product(itertools.permutations(range(3)), (True, False)):
        person = replace(strict, order=order, arc_first=arc_first)
        session = Session(env, policy, SimulatedOperator(person, seed=1), EXPERIMENTS["EXP-1"])
        session.run_episode(seed=3, lh_step=0)
        ratings = [t.rating for t in session.transitions]
        assert not any(t.override for t in session.transitions) and 0 not in ratings
        shares[arc_first].append(ratings.count(1) / len(ratings))
    assert all(0.70 <= s <= 0.75 for s in shares[True]), shares
    assert all(0.25 <= s <= 0.30 for s in shares[False]), shares


def test_skipped_feedback_and_myopia_can_be_drawn_for_a_study(tmp_path: Path) -> None:
    """The operator had both irrationalities, but a population could not give them: every
    participant had 0, and a study file's ``myopia`` was an unknown field. Their default
    ranges draw nothing, so the default's people are those drawn before they existed."""
    from shared_autonomy.study import run_study
    from shared_autonomy.study.config import load_study_config

    default = draw_population(10, n_objects=3, seed=4)
    assert draw_population(10, 3, seed=4, config=PopulationConfig()) == default
    study = tmp_path / "study.toml"
    study.write_text(
        "[study]\nparticipants = 3\nepisodes = 2\nexperiments = ['EXP-1']\n"
        "[population]\nskip_rate = [0.4, 0.6]\nmyopia = [1.0, 1.0]\n",
        encoding="utf-8",
    )
    config = load_study_config(study)
    people = draw_population(3, 3, seed=config.seed, config=config.population)
    assert all(0.4 <= p.params.skip_rate <= 0.6 and p.params.myopia == 1.0 for p in people)
    assert set(config.population.settings()) >= {"skip_rate", "myopia"}
    run_study(config, tmp_path / "study.sqlite")
    with closing(sqlite3.connect(tmp_path / "study.sqlite")) as con:
        shown, unrated = con.execute(
            "SELECT count(*), sum(rating = 0) FROM step WHERE source != 'human'"
        ).fetchone()
    assert 0.25 < unrated / shown < 0.75  # about half the actions left unrated


def test_a_myopic_person_heads_for_the_nearest_object() -> None:
    """Myopia 1: at every plan's start the nearest standing object, whatever the order."""
    at = _world((1, 2))  # [1, 1] one step Right; the preferred [1, 4] two steps Left
    for myopia, expected in ((0.0, Action.L), (1.0, Action.R)):
        op = _operator(replace(EXACT, myopia=myopia), order=(2, 0, 1))
        start = Prompt(Moment.PLAN_START, Allowed(direct=True), at, "EXP-3", 0, 0)
        assert op.respond(start).direct_action == expected


@pytest.mark.parametrize(("field", "rate"), [("feedback_noise", 0.2), ("skip_rate", 0.3)])
def test_rating_noise_and_skipped_ratings_happen_at_their_rates(field: str, rate: float) -> None:
    """Every other test ran without noise: a rating never flipped, or never skipped, passed
    them all (only the golden study's recording noticed)."""
    world = _world((0, 0))
    left = int(Action.L)
    quiet = replace(EXACT, override_propensity=0.0)
    exact = _operator(quiet).respond(_proposal(world, left)).rating
    assert exact != 0
    op = _operator(replace(EXACT, override_propensity=0.0, **{field: rate}))
    ratings = [op.respond(_proposal(world, left)).rating for _ in range(4000)]
    changed = np.mean([r == (-exact if field == "feedback_noise" else 0) for r in ratings])
    assert changed == pytest.approx(rate, abs=0.03)
    assert set(ratings) == {exact, -exact if field == "feedback_noise" else 0}
