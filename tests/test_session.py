"""The per-step protocol (Algorithm 2 in Algorithm 1's loop), branch by branch."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from numpy.typing import NDArray

from shared_autonomy.channels import EXPERIMENTS, Moment, SignalRefused, Signals
from shared_autonomy.env import Action, FellerBuncherEnv, Layout
from shared_autonomy.env.greedy import greedy_actions
from shared_autonomy.errors import ConfigError
from shared_autonomy.operators import ScriptedOperator, draw_population
from shared_autonomy.operators.base import EpisodeStart
from shared_autonomy.session import Session, UniformPolicy
from shared_autonomy.session.timing import PromptClock
from shared_autonomy.transitions import Source

L, R, F, B = (int(a) for a in Action)


class FixedPolicy:
    """The same preference everywhere, masked and renormalised."""

    def __init__(self, probs: list[float]) -> None:
        self.probs = np.asarray(probs, dtype=np.float64)

    def probabilities(
        self, obs: NDArray[np.float32], mask: NDArray[np.bool_]
    ) -> NDArray[np.float64]:
        p = self.probs * mask
        out: NDArray[np.float64] = p / p.sum()
        return out


class GreedyPolicy:
    """Mostly the scripted nearest-goal action of the env it watches."""

    def __init__(self, env: FellerBuncherEnv) -> None:
        self.env = env

    def probabilities(
        self, obs: NDArray[np.float32], mask: NDArray[np.bool_]
    ) -> NDArray[np.float64]:
        p = np.where(mask, 0.1, 0.0)
        p[greedy_actions(self.env.tables, self.env.state)[0]] = 0.7
        out: NDArray[np.float64] = p / p.sum()
        return out


# At the start [0, 0], B is masked; this prior ranks R > L > F (the §7.1 prior).
PAPER_PRIOR = [0.142, 0.673, 0.087, 0.098]


def _session(exp: str, script: list[Signals], moments: list[Moment] | None = None) -> Session:
    return Session(
        FellerBuncherEnv(),
        FixedPolicy(PAPER_PRIOR),
        ScriptedOperator(script, moments),
        EXPERIMENTS[exp],
    )


def test_no_input_executes_the_argmax() -> None:
    session = _session("EXP-2", [])
    session.reset(seed=0)
    [t] = session.step()
    prior = np.array(PAPER_PRIOR) * [1, 1, 1, 0]
    assert t.action == R and t.source is Source.AUTONOMY
    assert t.behaviour_prob == pytest.approx(prior[R] / prior.sum())
    assert (t.r2, t.r3, t.r4, t.rating, t.override) == (0.0, 0.0, 0.0, 0, False)
    assert t.reward == pytest.approx(t.r1) and t.cell == (0, 0)
    assert session.env.cell == (0, -1)


@pytest.mark.parametrize(
    ("exp", "rating", "r3"), [("EXP-2", 1, 1.0), ("EXP-2", -1, -1.0), ("EXP-1", 1, 0.0)]
)
def test_feedback_enters_r3_only_where_live_but_is_always_recorded(
    exp: str, rating: int, r3: float
) -> None:
    session = _session(exp, [Signals(rating=rating)])
    session.reset(seed=0)
    [t] = session.step()
    assert t.rating == rating and t.r3 == r3
    assert t.reward == pytest.approx(t.r1 + 8.0 * r3)


def test_override_without_direct_action_takes_the_next_best() -> None:
    session = _session("EXP-1", [Signals(override=True, rating=-1)])
    session.reset(seed=0)
    before = session.env.observe()
    over, chosen = session.step()
    assert over.source is Source.OVERRIDDEN and over.action == R and over.override
    assert over.proposed_by is Source.AUTONOMY
    assert over.r4 == -1.0 and over.r1 == 0.0 and over.reward == pytest.approx(-16.0)
    assert np.array_equal(over.next_obs, before) and np.array_equal(over.obs, before)
    assert chosen.source is Source.NEXT_BEST and chosen.action == L
    # Renormalised over the actions not overridden at s: L / (L + F).
    assert chosen.behaviour_prob == pytest.approx(0.142 / (0.142 + 0.087))
    assert session.env.cell == (0, 1)


def test_two_overrides_in_a_row_walk_down_to_the_third_ranked() -> None:
    session = _session("EXP-1", [Signals(override=True), Signals(override=True)])
    session.reset(seed=0)
    records = session.step()
    assert [(t.source, t.action) for t in records] == [
        (Source.OVERRIDDEN, R),
        (Source.OVERRIDDEN, L),
        (Source.NEXT_BEST, F),
    ]
    assert records[1].proposed_by is Source.NEXT_BEST
    assert records[2].behaviour_prob == pytest.approx(1.0)
    assert session.env.cell == (1, 0)


def test_override_of_the_last_remaining_action_is_refused_and_changes_nothing() -> None:
    session = _session("EXP-1", [Signals(override=True)] * 3)
    session.reset(seed=0)
    before = session.env.snapshot()
    with pytest.raises(SignalRefused, match="last permissible action"):
        session.step()
    assert session.transitions == []
    for name in before.__dataclass_fields__:
        assert np.array_equal(getattr(before, name), getattr(session.env.state, name))


def test_override_with_direct_action_executes_it_as_an_expert_sample() -> None:
    script = [Signals(override=True, rating=-1), Signals(direct_action=F)]
    session = _session("EXP-3", script)
    session.reset(seed=0)
    over, human = session.step()
    assert over.source is Source.OVERRIDDEN and over.action == R
    assert over.direct_action == F and over.r2 == -0.5  # R vs F: perpendicular
    assert over.reward == pytest.approx(4 * -0.5 + 8 * -1 + 16 * -1)
    assert human.source is Source.HUMAN and human.action == F and human.behaviour_prob == 1.0
    assert human.probs.tolist() == [0.0, 0.0, 1.0, 0.0] and human.r2 == 0.0
    assert session.env.cell == (1, 0) and session.env.state.carried[0] == 1


def test_direct_action_outside_its_window_is_refused() -> None:
    # EXP-1 allows no direct action at all: refused at the proposal, nothing recorded.
    session = _session("EXP-1", [Signals(direct_action=L)])
    session.reset(seed=0)
    with pytest.raises(SignalRefused, match="direct action is not allowed now"):
        session.step()
    assert session.transitions == [] and session.env.cell == (0, 0)


def test_out_of_range_direct_action_after_override_rolls_back_the_whole_step() -> None:
    session = _session("EXP-3", [Signals(override=True), Signals(direct_action=7)])
    session.reset(seed=0)
    with pytest.raises(SignalRefused, match=r"outside 0\.\.3"):
        session.step()
    assert session.transitions == [] and session.env.cell == (0, 0)
    session.operator.script = [Signals(override=True), Signals(direct_action=B)]  # type: ignore[attr-defined]
    with pytest.raises(SignalRefused, match="impermissible at cell"):
        session.step()
    assert session.transitions == []


def test_a_refused_step_also_rolls_back_the_short_horizon_step_it_opened() -> None:
    """Only the records and the world were checked: a refused step that left open the SH step
    its first (accepted) direct action opened made the retry propose SHFT's choice."""
    session = _session(
        "EXP-5", [Signals(direct_action=L), Signals(direct_action=L)],
        moments=[Moment.PLAN_START, Moment.PROPOSAL],
    )  # fmt: skip
    session.reset(seed=0)
    before = dict(vars(session.shft))
    with pytest.raises(SignalRefused):  # a direct action at the proposal, outside its window
        session.step()
    assert vars(session.shft) == before and session.transitions == []
    session.operator.script = [Signals(), Signals()]  # type: ignore[attr-defined]
    session.operator.moments = None  # type: ignore[attr-defined]
    [retry] = session.step()
    assert (retry.source, retry.action) == (Source.AUTONOMY, R)  # π0's argmax, no SH step


def test_the_overridden_direction_is_refused_as_the_direct_action() -> None:
    """It would be stored both as the rejected proposal and as the expert's choice."""
    session = _session("EXP-3", [Signals(override=True, rating=-1), Signals(direct_action=R)])
    session.reset(seed=0)
    with pytest.raises(SignalRefused, match="Right was just overridden here: give another"):
        session.step()
    assert session.transitions == [] and session.env.cell == (0, 0)
    session.operator.script = [Signals(override=True, rating=-1), Signals(direct_action=L)]  # type: ignore[attr-defined]
    over, chosen = session.step()
    assert over.action == R and chosen.action == L and chosen.source is Source.HUMAN


def test_direct_action_at_plan_start_opens_a_short_horizon_step_in_exp5() -> None:
    # The §7.1 situation: the human says L at [0, 0]; SHFT turns the proposal from R to L.
    session = _session("EXP-5", [Signals(direct_action=L)], moments=[Moment.PLAN_START])
    session.reset(seed=0)
    [t] = session.step()
    assert t.source is Source.SHFT and t.action == L and t.goal == (1, 1)
    assert np.allclose(t.probs, [0.589, 0.051, 0.36, 0], atol=0.002)
    assert np.allclose(t.prior, np.array(PAPER_PRIOR) * [1, 1, 1, 0] / 0.902, atol=1e-9)
    assert np.allclose(t.likelihood, [0.495, 0.009, 0.495, 0.0], atol=0.001)
    assert t.direct_action == L and t.r2 == 0.0
    [t2] = session.step()  # still in the SH step: F reaches g* = [1, 1]
    assert t2.source is Source.SHFT and t2.action == F and t2.direct_action is None
    assert session.env.state.carried[0] == 1


def test_metrics_count_only_the_autonomous_actions_shown_and_keep_the_per_length_ones() -> None:
    # EXP-5 at [0, 0]: no direct action at the plan start; R rated +1; then at [0, -1] the
    # proposal rated -1 and overridden, the human's F executed; then a proposal rated +1.
    script = [
        Signals(),
        Signals(rating=1),
        Signals(override=True, rating=-1),
        Signals(direct_action=F),
        Signals(rating=1),
    ]
    session = _session("EXP-5", script)
    session.reset(seed=0)
    for _ in range(3):
        session.step()
    result = session.result()
    sources = [t.source for t in result.transitions]
    assert sources[:3] == [Source.AUTONOMY, Source.OVERRIDDEN, Source.HUMAN]
    assert sources[3] is not Source.HUMAN
    assert (result.length, result.n_shown, result.n_positive, result.n_overrides) == (4, 3, 2, 1)
    assert result.satisfaction == pytest.approx(2 / 3)  # per autonomous action shown
    assert result.override_rate == pytest.approx(1 / 3)
    assert result.satisfaction_per_length == pytest.approx(2 / 4)  # the paper's literal wording
    assert result.override_rate_per_length == pytest.approx(1 / 4)


def test_without_direct_actions_both_definitions_agree() -> None:
    session = _session("EXP-1", [Signals(rating=1), Signals(rating=-1)])
    session.reset(seed=0)
    session.step()
    session.step()
    result = session.result()
    assert (result.length, result.n_shown, result.n_positive) == (2, 2, 1)
    assert result.satisfaction == result.satisfaction_per_length == 0.5
    assert result.override_rate == result.override_rate_per_length == 0.0


def test_exp4_records_the_goal_but_does_not_align() -> None:
    session = _session("EXP-4", [Signals(direct_action=L)], moments=[Moment.PLAN_START])
    session.reset(seed=0)
    [t] = session.step()
    assert t.source is Source.AUTONOMY and t.action == R and t.goal == (1, 1)
    assert t.r2 == -1.0  # R is the opposite of the human's L


def test_plan_start_window_reopens_after_each_unload() -> None:
    operator = ScriptedOperator([], moments=[])
    env = FellerBuncherEnv()
    session = Session(env, GreedyPolicy(env), operator, EXPERIMENTS["EXP-4"])
    assert session.run_episode(seed=0).terminated
    plan_starts = [p for p in operator.prompts if p.moment is Moment.PLAN_START]
    assert len(plan_starts) == 1 + 2  # episode start and after the first two unloads


@pytest.mark.parametrize("exp", list(EXPERIMENTS))
def test_reward_is_c_dot_r_and_dead_terms_are_zero(exp: str) -> None:
    config = EXPERIMENTS[exp]
    person = draw_population(1, n_objects=3, seed=3)[0]
    session = Session(FellerBuncherEnv(), UniformPolicy(), person.operator(), config)
    for episode in range(3):
        result = session.run_episode(seed=episode, lh_step=episode)
        for t in result.transitions:
            terms = (t.r1, t.r2, t.r3, t.r4)
            assert t.reward == pytest.approx(float(np.dot(config.weights, terms)))
            for live, value in zip(config.live_terms, terms, strict=True):
                if not live:
                    assert value == 0.0
            if t.source is Source.OVERRIDDEN:
                assert t.override and (t.r4 == -1.0 or not config.r4)


def test_same_population_seed_gives_identical_episodes() -> None:
    def run(seed: int) -> list[tuple[object, ...]]:
        person = draw_population(2, n_objects=3, seed=seed)[1]
        session = Session(
            FellerBuncherEnv(), UniformPolicy(), person.operator(), EXPERIMENTS["EXP-5"]
        )
        out = []
        for episode in range(3):
            for t in session.run_episode(seed=100 + episode, lh_step=episode).transitions:
                out.append((t.action, t.source, t.rating, t.override, t.direct_action, t.goal))
        return out

    assert run(5) == run(5)
    assert run(5) != run(6)


@pytest.mark.parametrize(
    "probs", [[0.1, 0.1, 0.1, 0.7], [float("nan"), 0.5, 0.5, 0.0], [0.0, 0.0, 0.0, 0.0]]
)
def test_a_base_policy_that_is_no_distribution_is_named(probs: list[float]) -> None:
    """Mass on B (outside the band at [0, 0]), a NaN, or nothing at all: refused, naming the
    policy, before anything is executed or recorded (a NaN was executed as L and recorded
    with a NaN behaviour probability)."""

    class Broken:
        def probabilities(self, obs: object, mask: object) -> np.ndarray:
            return np.array(probs)

    session = Session(FellerBuncherEnv(), Broken(), ScriptedOperator(), EXPERIMENTS["EXP-1"])
    session.reset(seed=0)
    with pytest.raises(ConfigError, match=r"the base policy \(Broken\) gave the probabilities"):
        session.step()
    assert session.transitions == [] and session.env.cell == (0, 0)


def test_a_wait_inside_begin_episode_is_not_counted_into_the_prompts_times() -> None:
    """A console's gate waits inside ``begin_episode`` (after a replay): that wait was counted
    into every ``shown_s`` of the episode, "seconds since the episode began"."""

    now = [0.0]  # the session's clock, moved by hand: the gate waits 100 s, a prompt 1 s

    class Gated(ScriptedOperator):
        def begin_episode(self, start: EpisodeStart) -> None:
            now[0] += 100.0
            super().begin_episode(start)

        def respond(self, prompt: Any) -> Signals:
            now[0] += 1.0
            return super().respond(prompt)

    session = Session(FellerBuncherEnv(), UniformPolicy(), Gated(), EXPERIMENTS["EXP-1"])
    session.clock = PromptClock(monotonic=lambda: now[0])
    session.reset(seed=0)
    session.step()
    session.step()
    times = [(t.shown_s, t.decision_s) for t in session.timings if t is not None]
    assert times == [(0.0, 1.0), (1.0, 1.0)]  # from the gate's end, not 100 s earlier


def test_unseeded_episodes_go_on_from_the_seeded_generator() -> None:
    """Gymnasium's meaning of an episode without a seed: the operator's randomness goes on,
    it is not replayed (each unseeded episode was handed seed 0)."""

    def run() -> list[list[tuple[object, ...]]]:
        person = draw_population(1, n_objects=3, seed=4)[0]
        session = Session(
            FellerBuncherEnv(), UniformPolicy(), person.operator(), EXPERIMENTS["EXP-1"]
        )
        session.reset(seed=3)
        episodes = []
        for _ in range(3):
            result = session.run_episode()
            episodes.append([(t.action, t.rating, t.override) for t in result.transitions])
        return episodes

    first = run()
    assert first == run()  # reproducible from the seeded reset
    assert len({repr(e) for e in first}) == 3  # and every episode its own


def _random_layout(rng: np.random.Generator) -> Layout:
    rings = int(rng.integers(1, 5))
    lo = int(rng.integers(-4, 1))
    hi = lo + int(rng.integers(2, 8))
    cells = [(r, t) for r in range(rings) for t in range(lo, hi + 1)]
    picks = rng.choice(len(cells), size=min(len(cells), int(rng.integers(3, 6))), replace=False)
    start, storage, *objects = (cells[i] for i in picks)
    return Layout(
        name="random",
        rings=rings,
        sectors=(lo, hi),
        start=start,
        objects=tuple(objects),
        storage=storage,
        capacity=int(rng.integers(1, 3)),
        max_steps=40,
    )


def test_a_thousand_simulated_episodes_on_random_layouts_stay_legal_and_end() -> None:
    rng = np.random.default_rng(2026)
    experiments = list(EXPERIMENTS.values())
    for episode in range(1000):
        layout = _random_layout(rng)
        env = FellerBuncherEnv(layout=layout)
        person = draw_population(1, n_objects=len(layout.objects), seed=episode)[0]
        session = Session(env, UniformPolicy(), person.operator(), experiments[episode % 5])
        result = session.run_episode(seed=episode, lh_step=episode)
        assert result.terminated or result.truncated
        for t in result.transitions:
            assert t.mask[t.action], (layout, t)
        assert result.n_executed <= layout.max_steps


def test_robot_backend_follows_the_world_through_overrides_and_undo() -> None:
    from shared_autonomy.robot import GridBackend

    env = FellerBuncherEnv()
    robot = GridBackend(env.layout)
    script = [Signals(override=True), Signals(), Signals(override=True), Signals(direct_action=F)]
    session = Session(
        env, FixedPolicy(PAPER_PRIOR), ScriptedOperator(script), EXPERIMENTS["EXP-3"], backend=robot
    )
    session.reset(seed=0)
    while not session.done and len(session.transitions) < 12:
        session.step()
        assert robot.cell == env.cell
    assert any(t.source is Source.HUMAN for t in session.transitions)
    assert sum(t.override for t in session.transitions) == 2


class WatchingPolicy(UniformPolicy):
    """Uniform, and notes whether each observation it is given is the env's, encoded anew."""

    def __init__(self, env: FellerBuncherEnv) -> None:
        self.env = env
        self.fresh: list[bool] = []

    def probabilities(
        self, obs: NDArray[np.float32], mask: NDArray[np.bool_]
    ) -> NDArray[np.float64]:
        self.fresh.append(np.array_equal(obs, self.env.observe()))
        return super().probabilities(obs, mask)


@pytest.mark.parametrize("encoder", ["paper", "rich"])
def test_every_decision_reads_the_observation_of_the_world_it_is_in(encoder: str) -> None:
    """The observation an executed action returned is handed to the next decision (not
    encoded twice) only while it is still the world's: a direct action or a new episode
    re-encode."""
    env = FellerBuncherEnv(encoder=encoder)
    people = draw_population(3, n_objects=3, seed=5)
    for person, name in zip(people, ("EXP-1", "EXP-4", "EXP-5"), strict=True):
        policy = WatchingPolicy(env)
        session = Session(env, policy, person.operator(), EXPERIMENTS[name])
        for seed in range(3):
            session.run_episode(seed=seed)
        assert len(policy.fresh) > 20 and all(policy.fresh)


def test_a_robot_that_fails_mid_step_leaves_the_session_as_before_the_step() -> None:
    """The world advances before the robot grabs: a grab that raised left the world moved and
    the object carried while the robot held nothing, and the next step failed on it."""
    from shared_autonomy.robot import GridBackend

    class GripperFault(RuntimeError):
        pass

    class FailsOnce(GridBackend):
        failed = False

        def _grab(self, cell, objects):  # type: ignore[no-untyped-def]
            if not self.failed:
                self.failed = True
                raise GripperFault("the gripper did not close (a test)")
            return super()._grab(cell, objects)

    def play(backend: GridBackend) -> tuple[list[tuple[int, str]], int]:
        env = FellerBuncherEnv(layout="paper")

        class Greedy:
            def probabilities(self, obs: NDArray[np.float64], mask: NDArray[np.bool_]) -> NDArray:
                p = np.full(4, 0.01) * mask
                p[int(greedy_actions(env.tables, env.state)[0])] = 1.0
                return p / p.sum()

        session = Session(env, Greedy(), ScriptedOperator(), EXPERIMENTS["EXP-1"], backend=backend)
        session.reset(seed=0)
        records, failures = [], 0
        while not session.done:
            before = (env.cell, int(env.state.carried[0]), int(env.state.steps[0]))
            robot = (backend.cell, backend.carried)
            try:
                records += session.step()
            except GripperFault:
                failures += 1
                assert (env.cell, int(env.state.carried[0]), int(env.state.steps[0])) == before
                assert (backend.cell, backend.carried) == robot
        return [(t.action, t.source.value) for t in records], failures

    layout = FellerBuncherEnv(layout="paper").layout
    clean, none = play(GridBackend(layout))
    retried, once = play(FailsOnce(layout))
    assert (none, once) == (0, 1) and retried == clean


def test_a_run_that_stops_mid_step_leaves_the_robot_where_it_is() -> None:
    """The operator gone (the console shut down): the records and the world are as before the
    step, and the robot is not sent back (its next episode homes it; a lost arm would wait
    out its arrival limit for every move taken back)."""
    from shared_autonomy.operators import OperatorGone
    from shared_autonomy.robot import GridBackend

    class Gone(ScriptedOperator):
        def respond(self, prompt):  # type: ignore[no-untyped-def]
            raise OperatorGone("the console was shut down (a test)")

    class Counting(GridBackend):
        undone = 0

        def undo(self) -> None:
            self.undone += 1
            super().undo()

    env = FellerBuncherEnv(layout="paper")
    backend = Counting(env.layout)
    session = Session(env, UniformPolicy(), Gone(), EXPERIMENTS["EXP-1"], backend=backend)
    session.reset(seed=0)
    with pytest.raises(OperatorGone):
        session.step()  # EXP-1 moves the arm to show the proposal, then asks
    assert backend.undone == 0 and backend.cell != env.cell == (0, 0)
    assert session.transitions == [] and int(env.state.steps[0]) == 0


def test_an_operator_that_shows_the_plan_gets_one_with_each_proposal() -> None:
    """The plan (SPEC §4) is computed only for an operator that shows it: the proposal's cell,
    then π0's most likely moves on a copy of the world, which itself does not move."""

    class Showing(ScriptedOperator):
        shows_plan = True

        def __init__(self) -> None:
            super().__init__([])
            self.seen: list[Any] = []

        def respond(self, prompt: Any) -> Signals:
            self.seen.append(prompt)
            return super().respond(prompt)

    for operator, shown in ((Showing(), True), (ScriptedOperator(), False)):
        session = Session(
            FellerBuncherEnv(), FixedPolicy(PAPER_PRIOR), operator, EXPERIMENTS["EXP-5"]
        )
        session.reset(seed=0)
        session.step()
        if not shown:
            continue
        plan_start, proposal = operator.seen  # type: ignore[attr-defined]
        assert plan_start.plan == ()
        # R at [0, 0] (the prior's argmax), then R on to θ = −3, where R leaves the band and L
        # is the next best: the fixed prior's own continuation, six moves.
        assert proposal.plan == ((0, -1), (0, -2), (0, -3), (0, -2), (0, -3), (0, -2))
        assert session.env.cell == (0, -1) and session.env.state.steps[0] == 1


@pytest.mark.parametrize(
    "experiment", ["EXP-1", "EXP-4", "EXP-5", "EXP-5:blend", "EXP-5:hindsight"]
)
def test_the_robot_keeps_to_its_drawn_plan_while_no_one_steps_in(experiment: str) -> None:
    """The plan's next cell is where the next step's proposal goes, in every condition: the
    plan showed π0's own moves, which SHFT and the blends then left (1 in 98 kept under a
    blend), so a person could have read the condition from the page."""
    from shared_autonomy.channels import get_experiment
    from shared_autonomy.env.geometry import next_cell
    from shared_autonomy.policy import load_base_policy

    class Steering(ScriptedOperator):  # a direct action at each plan start, then Good, and an
        shows_plan = True  # override at every third proposal

        def __init__(self) -> None:
            super().__init__([])
            self.seen: list[Any] = []

        def respond(self, prompt: Any) -> Signals:
            self.seen.append(prompt)
            if prompt.moment is Moment.PLAN_START:
                allowed = [a for a in range(4) if prompt.world.mask[a]]
                return Signals(direct_action=allowed[len(self.seen) % len(allowed)])
            if prompt.moment is Moment.PROPOSAL:
                third = len(self.seen) % 3 == 0 and prompt.allowed.override
                return Signals(override=True) if third else Signals(rating=1)
            return Signals()

    policy = load_base_policy("paper")
    operator = Steering()
    session = Session(
        FellerBuncherEnv(encoder=policy.encoder_name), policy, operator, get_experiment(experiment)
    )
    session.reset(seed=2)
    executed, following = [], []
    while not session.done:
        before = len(operator.seen)
        session.step()
        shown = [p for p in operator.seen[before:] if p.moment is Moment.PROPOSAL]
        following.append(shown[0])
        executed.append(shown[-1])
    pairs = [
        (shown.plan[1], next_cell(after.world.cell, after.proposal))
        for shown, after in zip(executed, following[1:], strict=False)
        if len(shown.plan) > 1
    ]
    assert len(pairs) > 20 and all(planned == went for planned, went in pairs)
