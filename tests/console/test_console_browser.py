"""The console in a real headless Chromium (Playwright): a participant's whole session.

Every test starts its own console on 127.0.0.1 (a free port), on the tiny ``lab`` layout
with a fresh untrained policy, and drives the page as a person does: buttons found by their
accessible names, keys, a gamepad. The database is checked afterwards.
"""

from __future__ import annotations

import itertools
from typing import Any

import pytest
from console_kit import (
    ARTIFACTS,
    api_state,
    approaches,
    goal_of,
    open_console,
    page_state,
    press,
    step_rows,
    toward,
    wait_settled,
)

from shared_autonomy.store import read_study_frames
from shared_autonomy.study.procedure import ProcedureConfig
from shared_autonomy.study.questionnaire import ITEMS

NAMES = ("Left", "Right", "Forward", "Back")
ARROWS = ("ArrowLeft", "ArrowRight", "ArrowUp", "ArrowDown")
ALL = ("Override", "Good", "Bad", *NAMES, "Continue")


def enabled(page: Any) -> set[str]:
    return {n for n in ALL if page.get_by_role("button", name=n, exact=True).is_enabled()}


def db_of(console: Any) -> str:
    return str(console.specs[0].db)


def test_a_full_exp5_episode_clicked_through_is_stored_like_a_simulated_one(
    make_console: Any, new_page: Any
) -> None:
    console = make_console("EXP-5", procedure=ProcedureConfig(bars=True))
    page = new_page()
    state = open_console(page, console)
    assert state["prompt"]["moment"] == "plan_start" and state["prompt"]["step"] == 0
    assert page.get_by_role("button", name="Continue", exact=True).is_enabled()
    state = press(page, "Continue")  # no direction at the first plan start
    plan_hints: dict[int, int] = {}  # protocol step -> direction given at its plan start
    overridden_then_direct = False
    reloaded = False
    screenshot = ARTIFACTS / "console-exp5.png"
    accept_next = shot = False
    for _ in range(300):
        prompt, world = state["prompt"], state["world"]
        if prompt is None:
            break
        goal = goal_of(world)
        if prompt["moment"] == "plan_start":  # right after an unload (EXP-4/5's window)
            action = toward(world, goal)
            plan_hints[prompt["step"]] = action
            state = press(page, NAMES[action])
            accept_next = True
        elif prompt["moment"] == "after_override":
            action = toward(world, goal)
            state = press(page, NAMES[action], key=ARROWS[action])
            overridden_then_direct = True
        elif accept_next:  # the proposal right after a plan-start direction: SHFT aligned it
            assert prompt["shft"] and api_state(console)["prompt"]["proposed_by"] == "shft"
            assert page.locator("#posterior-group").is_visible()
            bars = page.locator("#bars").get_by_role("listitem", name="Left")
            assert bars.count() == 2  # prior and posterior
            if not shot:
                ARTIFACTS.mkdir(exist_ok=True)
                page.screenshot(path=str(screenshot), full_page=True)
                shot = True
            accept_next = False
            if approaches(world, prompt["proposal"], goal):
                state = press(page, "Good", key="g")
            else:
                state = press(page, "Bad", key="b")  # one press: rated −1, the action runs
        elif not reloaded and prompt["step"] >= 3:
            before = page_state(page)
            page.reload()
            after = wait_settled(page, None)
            assert after["prompt"]["id"] == before["prompt"]["id"]
            assert after["prompt"]["step"] == before["prompt"]["step"]
            assert after["counters"] == before["counters"]
            assert page.get_by_role("button", name="Good", exact=True).is_enabled()
            reloaded = True
            state = after
        elif not overridden_then_direct or not approaches(world, prompt["proposal"], goal):
            state = press(page, "Override")
        else:
            state = press(page, "Good")
    page.wait_for_function(
        "() => ['questionnaire', 'error'].includes(window.saConsole.state.phase)"
    )
    assert page_state(page)["phase"] == "questionnaire", page_state(page)["message"]
    assert reloaded and overridden_then_direct and plan_hints, "the episode was too short"
    assert "learning" in page.evaluate("window.saConsole.phases")
    finished = api_state(console)
    counters = finished["counters"]
    assert finished["world"]["remaining"] == [] and finished["world"]["carried"] == 0
    assert finished["world"]["cell"] == [0, 3]  # the lab's storage

    # The questionnaire: five Table-3 items on a 7-point scale.
    submit = page.get_by_role("button", name="Submit answers")
    assert page.get_by_text(ITEMS[1]).is_visible() and submit.is_disabled()
    scores = {1: 6, 2: 5, 3: 7, 4: 4, 5: 2}
    for item, score in scores.items():
        group = page.get_by_role("group", name=f"{item}. {ITEMS[item]}")
        group.get_by_label(str(score), exact=True).check()
    submit.click()
    page.wait_for_function("() => window.saConsole.state.phase === 'done'", timeout=120_000)
    assert page.get_by_role("link", name="Open the analysis report").count() == 0  # blinded
    dashboard = page.context.new_page()
    dashboard.goto(console.settings.experimenter_url)
    link = dashboard.get_by_role("link", name="Open the analysis report")
    link.wait_for(state="visible")
    with dashboard.context.expect_page() as opened:
        link.click()
    report = opened.value
    report.wait_for_load_state()
    assert report.title() == "Shared-autonomy study analysis"
    assert report.url.endswith("/report/report.html")

    frames = read_study_frames(db_of(console))
    steps = frames["steps"].sort_values("step").reset_index(drop=True)
    episode = frames["episodes"].iloc[0]
    assert bool(episode.success) and episode.status == "complete"
    assert len(steps) == episode.episode_length == counters["n_steps"]
    assert episode.n_positive == counters["n_positive"] == (steps.rating > 0).sum()
    assert episode.n_negative == counters["n_negative"] == (steps.rating < 0).sum()
    assert episode.n_overrides == counters["n_overrides"] == steps.override.sum()
    assert episode.n_direct == counters["n_direct"]
    assert list(steps.step) == list(range(len(steps)))  # nothing lost or doubled by the reload
    for step, action in plan_hints.items():
        row = steps[steps.step == step].iloc[0]
        assert row.direct_action == action and row.source == "shft"
    sources = list(steps.source)
    pairs = list(itertools.pairwise(sources))
    assert ("overridden", "human") in pairs
    human = steps[steps.source == "human"]
    assert (human.action == human.direct_action).all() and (human.behaviour_prob == 1.0).all()
    assert len(frames["updates"]) == 1 and len(frames["checkpoints"]) == 1
    q = frames["questionnaire"].sort_values("item")
    assert dict(zip(q["item"], q.score, strict=True)) == scores
    assert set(q.synthetic) == {False}
    assert list(frames["runs"].participant_kind) == ["human"]


@pytest.mark.parametrize("experiment", ["EXP-1", "EXP-2", "EXP-3", "EXP-4", "EXP-5"])
def test_buttons_are_gated_as_table_2_says(
    make_console: Any, new_page: Any, experiment: str
) -> None:
    console = make_console(experiment)
    page = new_page()
    state = open_console(page, console)
    hints = page.locator("#hints")
    if experiment in ("EXP-4", "EXP-5"):  # a direct action at the start of each plan
        assert state["prompt"]["moment"] == "plan_start"
        assert enabled(page) == {"Left", "Right", "Forward", "Continue"}  # Back leaves the band
        assert "Back would leave the band at ring 0, sector 0" in hints.inner_text()
        assert "nothing to override" in hints.inner_text()
        state = press(page, "Continue")
    assert state["prompt"]["moment"] == "proposal"
    feedback = {"Good", "Bad", "Override", "Continue"}
    assert enabled(page) == feedback
    expected = {
        "EXP-1": "no direct actions in this part: rate the robot's action, or override it",
        "EXP-2": "no direct actions in this part: rate the robot's action, or override it",
        "EXP-3": "direct actions come only right after an override",
        "EXP-4": "direct actions come right after an override, and at the start of each "
        "plan (after each unload)",
        "EXP-5": "direct actions come right after an override, and at the start of each "
        "plan (after each unload)",
    }[experiment]
    assert f"Left, Right, Forward, Back: {expected}" in hints.inner_text()
    assert page.get_by_role("button", name="Left", exact=True).get_attribute("title") == expected
    state = press(page, "Override")
    if experiment in ("EXP-1", "EXP-2"):  # R4 w/o aH: the autonomy's next best, no window
        assert state["prompt"]["moment"] == "proposal"
        assert api_state(console)["prompt"]["proposed_by"] == "next_best"
        assert enabled(page) == feedback
    else:  # R4 w/ aH: the human may give the action now
        assert state["prompt"]["moment"] == "after_override"
        mask, overridden = state["world"]["mask"], state["prompt"]["overridden"]
        directions = {n for a, n in enumerate(NAMES) if mask[a] and a not in overridden}
        assert enabled(page) == directions | {"Continue"}  # not the direction just overridden
        assert "already overridden" in hints.inner_text()
        assert f"{NAMES[overridden[-1]]} was just overridden here" in hints.inner_text()


def test_keyboard_shortcuts_drive_every_channel(make_console: Any, new_page: Any) -> None:
    console = make_console("EXP-5")
    page = new_page()
    state = open_console(page, console)
    for name, key in (("Forward", "↑ W"), ("Good", "G"), ("Override", "O"), ("Continue", "Space")):
        assert key in page.get_by_role("button", name=name, exact=True).inner_text()
    state = press(page, "Forward", key="w")  # plan start: a direction as a hint
    assert state["last_answer"] == "Forward" and state["counters"]["n_direct"] == 1
    assert state["prompt"]["moment"] == "proposal"
    proposal = state["prompt"]["proposal"]
    state = press(page, "Override", key="o")  # one press: rejected and rated −1
    assert state["prompt"]["moment"] == "after_override"
    assert state["last_answer"] == f"Override {NAMES[proposal]}"
    action = next(a for a in range(4) if state["world"]["mask"][a] and a != proposal)
    state = press(page, NAMES[action], key=ARROWS[action])
    assert state["prompt"]["moment"] == "proposal"
    state = press(page, "Good", key="g")
    state = press(page, "Continue", key=" ")
    assert state["counters"] == {
        "n_steps": 4,
        "n_overrides": 1,
        "n_positive": 1,
        "n_negative": 1,
        "n_direct": 2,
        "n_shown": 3,
    }
    rows = step_rows(db_of(console))
    assert [r["source"] for r in rows[:2]] == ["overridden", "human"]
    assert [r["rating"] for r in rows] == [-1, 0, 1, 0]
    assert rows[0]["action"] == proposal and rows[0]["override"]
    assert rows[1]["action"] == rows[1]["direct_action"] == action


def test_a_gamepad_drives_the_buttons_by_the_documented_mapping(
    make_console: Any, new_page: Any
) -> None:
    console = make_console("EXP-5")
    page = new_page()
    # Chromium headless has no pads: stand one in for navigator.getGamepads().
    page.add_init_script(
        """
        window.__pad = {index: 0, id: "test pad (STANDARD GAMEPAD)", mapping: "standard",
                        connected: true, axes: [0, 0, 0, 0],
                        buttons: Array.from({length: 17}, () => ({pressed: false, value: 0}))};
        navigator.getGamepads = () => [window.__pad];
        window.__press = (i, down) => { window.__pad.buttons[i] = {pressed: down, value: +down}; };
        """
    )
    open_console(page, console)
    page.evaluate(
        "() => window.dispatchEvent("
        "Object.assign(new Event('gamepadconnected'), {gamepad: window.__pad}))"
    )
    assert "test pad" in page.locator("#gamepad").inner_text()

    def pad(index: int) -> dict[str, Any]:
        old = page_state(page)["prompt"]["id"]
        page.evaluate(f"window.__press({index}, true)")
        page.wait_for_function(
            "old => window.saConsole.state.prompt && window.saConsole.state.prompt.id !== old",
            arg=old,
        )
        page.evaluate(f"window.__press({index}, false)")
        return wait_settled(page, old)

    state = pad(12)  # D-pad up: Forward
    assert state["last_answer"] == "Forward"
    state = pad(0)  # A: Good
    assert state["last_answer"] == "Good"
    if state["prompt"]["moment"] == "plan_start":
        state = pad(9)  # Start: Continue
    state = pad(2)  # X: Override
    assert state["last_answer"].startswith("Override")
    state = pad(3)  # Y: Continue (no direction after the override)
    assert state["last_answer"] == "Continue"


def test_malformed_out_of_range_and_disallowed_messages_are_refused_and_the_page_goes_on(
    make_console: Any, new_page: Any
) -> None:
    console = make_console("EXP-5")
    page = new_page()
    state = open_console(page, console)
    pid = state["prompt"]["id"]
    bad = [
        ("this is not json", "message is not JSON"),
        ({"type": "dance"}, "unknown message type 'dance'"),
        ({"type": "signals", "prompt": pid, "direct_action": 7}, "field 'direct_action' = 7"),
        ({"type": "signals", "prompt": pid, "override": True}, "an override is not allowed now"),
        ({"type": "signals", "prompt": pid, "rating": 1}, "a rating is not"),
        (
            {"type": "signals", "prompt": pid, "direct_action": 3},
            "direct action B is impermissible",
        ),
        ({"type": "signals", "prompt": pid + 5}, f"prompt {pid + 5} is not the open one"),
        ({"type": "questionnaire", "run": 1, "scores": [4] * 5}, "no questionnaire is open"),
    ]
    for count, (message, reason) in enumerate(bad, start=1):
        page.evaluate("m => window.saConsole.send(m)", message)
        page.wait_for_function("n => window.saConsole.refusals.length >= n", arg=count)
        assert reason in page.evaluate("window.saConsole.refusals")[-1]
        assert reason in page.locator("#refusal").inner_text()
    now = api_state(console)
    assert now["prompt"]["id"] == pid and now["counters"]["n_direct"] == 0
    assert step_rows(db_of(console)) == []
    state = press(page, "Right")  # the page goes on
    assert state["counters"]["n_direct"] == 1

    # A flood is rate-limited with a reason; the page goes on once it has passed.
    refused = len(page.evaluate("window.saConsole.refusals"))
    page.evaluate("for (let i = 0; i < 300; i++) window.saConsole.send({type: 'ping'})")
    page.wait_for_function(
        "n => window.saConsole.refusals.slice(n).some(r => r.startsWith('too many messages'))",
        arg=refused,
    )
    page.wait_for_timeout(2500)  # let the bucket refill (no timing is asserted)
    state = press(page, "Good")
    assert state["counters"]["n_positive"] == 1


def test_a_second_tab_watches_and_a_dropped_connection_resumes(
    make_console: Any, new_page: Any
) -> None:
    console = make_console("EXP-3")
    first, second = new_page(), new_page()
    state = open_console(first, console)
    open_console(second, console)
    second.wait_for_function(
        "() => window.saConsole.control && window.saConsole.control.tabs === 2"
    )
    assert first.locator("#role").inner_text() == "You hold control."
    assert "another tab holds control" in second.locator("#role").inner_text()
    assert enabled(second) == set()
    pid = state["prompt"]["id"]
    second.evaluate("p => window.saConsole.send({type: 'signals', prompt: p, rating: 1})", pid)
    second.wait_for_function("() => window.saConsole.refusals.length === 1")
    assert "this tab only watches" in second.evaluate("window.saConsole.refusals")[0]
    assert second.get_by_role("button", name="Take control").is_hidden()

    # The watcher follows the controller's answers live.
    state = press(first, "Good")
    second.wait_for_function(
        "p => window.saConsole.state.prompt.id === p", arg=state["prompt"]["id"]
    )

    # A dropped connection: the page reconnects to the same open prompt; a stale resend is
    # refused, so nothing is doubled.
    before = state["prompt"]
    first.evaluate("window.saConsole.socket.close()")
    first.wait_for_function("() => document.body.dataset.connection === 'closed'")
    first.wait_for_function(
        "() => window.saConsole.you && window.saConsole.you.control && "
        "document.body.dataset.connection === 'open'"
    )
    assert page_state(first)["prompt"]["id"] == before["id"]
    assert page_state(first)["prompt"]["step"] == before["step"]
    state = press(first, "Good")
    first.evaluate("p => window.saConsole.send({type: 'signals', prompt: p, rating: 1})", pid)
    first.wait_for_function("() => window.saConsole.refusals.length >= 1")
    assert f"prompt {pid} is not the open one" in first.evaluate("window.saConsole.refusals")[-1]
    assert [r["step"] for r in step_rows(db_of(console))] == [0, 1]

    # The controller closes its tab: the watcher may take control and act.
    first.close()
    second.wait_for_function("() => window.saConsole.control && !window.saConsole.control.held")
    take = second.get_by_role("button", name="Take control")
    assert take.is_visible()
    take.click()
    second.wait_for_function("() => window.saConsole.you.control")
    state = press(second, "Good")
    assert state["counters"]["n_positive"] == 3


def test_a_page_from_another_origin_cannot_open_the_socket(
    make_console: Any, new_page: Any
) -> None:
    console = make_console("EXP-5")
    page = new_page()
    page.set_content("<!doctype html><title>elsewhere</title>")
    url = f"ws://127.0.0.1:{console.settings.port}/ws?token={console.settings.token}"
    code, reason = page.evaluate(
        """url => new Promise(done => {
            const ws = new WebSocket(url);
            ws.onclose = (event) => done([event.code, event.reason]);
        })""",
        url,
    )
    assert (code, reason) == (1008, "origin is not this console's own")


def test_the_page_draws_the_robots_plan_with_each_proposal(
    make_console: Any, new_page: Any
) -> None:
    """SPEC §4: the autonomy-to-human channel shows the proposed action and the plan. The
    page drew the proposal's arrow only; now also the plan, from the end-effector through the
    cells the session planned (the proposal's first), and none where nothing is proposed."""
    console = make_console("EXP-1")
    page = new_page()
    state = open_console(page, console)
    assert state["prompt"]["moment"] == "proposal"
    plan = state["prompt"]["plan"]
    cell, proposal = state["world"]["cell"], state["prompt"]["proposal"]
    delta = ((0, 1), (0, -1), (1, 0), (-1, 0))[proposal]
    assert plan and plan[0] == [cell[0] + delta[0], cell[1] + delta[1]]
    assert all(abs(a[0] - b[0]) + abs(a[1] - b[1]) == 1 for a, b in itertools.pairwise(plan))
    drawn = page.locator("svg#world polyline.plan")
    assert drawn.count() == 1
    assert drawn.get_attribute("data-cells") == " ".join(f"{r},{t}" for r, t in plan)
    assert len(drawn.get_attribute("points").split()) == len(plan) + 1  # from the effector
    state = press(page, "Override")  # EXP-1: the next best is proposed, with its own plan
    assert state["prompt"]["moment"] == "proposal" and state["prompt"]["plan"] != plan
    assert page.locator("svg#world polyline.plan").get_attribute("data-cells") == " ".join(
        f"{r},{t}" for r, t in state["prompt"]["plan"]
    )
