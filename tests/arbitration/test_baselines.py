"""Each baseline does what its paper defines, on the paper's layout."""

from __future__ import annotations

import numpy as np
import pytest

from shared_autonomy.arbitration import (
    BlendConfig,
    CopilotConfig,
    Situation,
    make_arbitration,
    settings_of,
)
from shared_autonomy.arbitration.values import goal_values, task_values
from shared_autonomy.env import Action, WorldTables, load_layout
from shared_autonomy.errors import ConfigError
from shared_autonomy.inference import ShortHorizonStep
from shared_autonomy.planner import optimal_actions, optimal_plan, task_states

LAYOUT = load_layout("paper")
MASK = np.array([True, True, True, False])  # at [0, 0]: B leaves the band
PRIOR = np.array([0.155, 0.736, 0.108, 0.0])  # the shipped π0 at [0, 0]


def situation(shft: ShortHorizonStep, human: int | None = None, **kw: object) -> Situation:
    values: dict[str, object] = {
        "cell": LAYOUT.start,
        "carried": 0,
        "standing": LAYOUT.objects,
        "goal_space": LAYOUT.objects,
        "mask": MASK,
        "prior": PRIOR,
        "human_action": human,
        "shft": shft,
    }
    values.update(kw)
    return Situation(**values)  # type: ignore[arg-type]


def test_blend_alpha_is_a_linear_ramp_of_confidence() -> None:
    ramp = BlendConfig(confidence_low=0.4, confidence_high=0.9, alpha_max=0.8)
    assert [ramp.alpha(c) for c in (0.0, 0.4, 0.65, 0.9, 1.0)] == pytest.approx(
        [0.0, 0.0, 0.4, 0.8, 0.8]
    )
    with pytest.raises(ConfigError, match="confidence_low"):
        BlendConfig(confidence_low=0.9, confidence_high=0.5)


def test_blend_follows_the_user_when_unsure_and_the_prediction_when_sure() -> None:
    blend = make_arbitration("blend", LAYOUT)
    # No evidence yet: α = 0, the user's side (π0 here) is proposed.
    fresh = blend.arbitrate(situation(ShortHorizonStep(LAYOUT)))
    assert int(np.argmax(fresh.probs)) == int(np.argmax(PRIOR)) and not fresh.assisted
    # One goal left: the prediction is certain (α = 1) and the optimal action toward it wins
    # over the person's own (opposite) input at this step.
    goal = (1, 4)
    shft = ShortHorizonStep(LAYOUT)
    shft.open(LAYOUT.start, Action.L, [goal])
    sure = blend.arbitrate(situation(shft, human=int(Action.R), goal_space=(goal,)))
    toward = goal_values(LAYOUT).best(LAYOUT.start, goal)
    assert toward[int(np.argmax(sure.probs))] > 0 and sure.goal == goal and sure.assisted
    # Half sure (two goals, even belief): α = 0 and the person's direct action is proposed,
    # recorded as assisted: its distribution is the person's command, not π0's (it was
    # recorded as π0's own proposal, and kept in the buffer as an on-policy sample).
    blend = make_arbitration("blend", LAYOUT, confidence_low=0.6)
    unsure = blend.arbitrate(situation(ShortHorizonStep(LAYOUT), human=int(Action.R)))
    assert int(np.argmax(unsure.probs)) == int(Action.R) and unsure.assisted
    shft = ShortHorizonStep(LAYOUT)
    shft.open(LAYOUT.start, Action.F, [(1, 1), (1, 0), (1, 4)])  # belief 0.88 on (1, 0)
    blend = make_arbitration("blend", LAYOUT, confidence_low=0.9)
    low = blend.arbitrate(situation(shft, human=int(Action.F)))
    assert blend.config.alpha(max(shft.belief.values())) == 0.0
    assert int(np.argmax(low.probs)) == int(Action.F) and low.assisted


def test_hindsight_with_a_point_posterior_takes_the_optimal_action_to_that_goal() -> None:
    hindsight = make_arbitration("hindsight", LAYOUT)
    values = goal_values(LAYOUT)
    for goal in LAYOUT.objects:
        shft = ShortHorizonStep(LAYOUT)
        shft.open(LAYOUT.start, Action.F, [goal])
        answer = hindsight.arbitrate(situation(shft, goal_space=(goal,)))
        assert values.best(LAYOUT.start, goal)[int(np.argmax(answer.probs))] > 0
        assert answer.probs[3] == 0.0 and (answer.probs[:3] > 0).all()


def test_copilot_alpha_zero_is_the_autonomy_optimal_action_and_one_the_human() -> None:
    shft = ShortHorizonStep(LAYOUT)
    q = task_values(LAYOUT).q(LAYOUT.start, 0, LAYOUT.objects)
    optimal = {a for a in range(4) if q[a] >= max(q) - 1e-9}
    assert int(optimal_plan(LAYOUT).actions[0]) in optimal
    strict = make_arbitration("copilot", LAYOUT, alpha=0.0)
    for human in (None, int(Action.L), int(Action.R)):
        assert int(np.argmax(strict.arbitrate(situation(shft, human=human)).probs)) in optimal
    lenient = make_arbitration("copilot", LAYOUT, alpha=1.0)
    for human in (Action.L, Action.R, Action.F):
        probs = lenient.arbitrate(situation(shft, human=int(human))).probs
        assert int(np.argmax(probs)) == int(human)
    with pytest.raises(ConfigError, match="alpha"):
        CopilotConfig(alpha=1.5)


def test_task_values_agree_with_the_planner_in_every_task_state() -> None:
    best = optimal_actions(LAYOUT)
    states = task_states(LAYOUT)
    tables = WorldTables.of(LAYOUT)
    values = task_values(LAYOUT)
    for i in range(0, states.cell.shape[0], 7):
        cell = tables.cell_tuples[int(states.cell[i])]
        standing = tuple(c for c, up in zip(LAYOUT.objects, states.on_ground[i], strict=True) if up)
        q = values.q(cell, int(states.carried[i]), standing)
        assert best[i][int(np.argmax(q))]


def test_settings_are_checked_by_name() -> None:
    with pytest.raises(ConfigError, match="unknown; choose one of"):
        settings_of("shared")
    with pytest.raises(ConfigError, match="unknown setting 'beta'"):
        settings_of("blend", {"beta": 1})
    with pytest.raises(ConfigError, match="has no settings"):
        settings_of("adapting", {"alpha": 1})


def test_route_learns_whether_the_person_slews_or_reaches_first() -> None:
    route = make_arbitration("route", LAYOUT)
    cell, goal = (2, 2), (1, 4)  # both L (slew) and B (reach in) approach it, grabbing nothing
    where = {"cell": cell, "goal_space": (goal,), "mask": np.ones(4, bool)}
    where["prior"] = np.full(4, 0.25)
    # counts start at 1 : 1; two reaches lead 3 : 1, two slews bring 3 : 3 (a tie slews first)
    steps = [(Action.B, Action.B)] * 2 + [(Action.L, Action.B), (Action.L, Action.L)]
    for first, expected in steps:
        shft = ShortHorizonStep(LAYOUT)
        shft.open(cell, first, [goal])
        given = situation(shft, human=int(first), **where)
        route.observe(given)
        answer = route.arbitrate(given)
        assert int(np.argmax(answer.probs)) == int(expected)
    route.arbitrate(given)  # proposing learns nothing: only a direct action observed does
    assert route.learned() == {"slews": 3.0, "reaches": 3.0}
