"""The blinded participant's page and the experimenter's dashboard, in a real browser: two
participants through a counterbalanced study with practice and gates. The participant's page
never shows an experiment name, a method word or a report link; the dashboard shows the
condition, pauses the participant and opens the gate; the order, the practice block and the
prompt times are stored."""

from __future__ import annotations

import re
from dataclasses import replace
from pathlib import Path
from typing import Any

from console_kit import choose_press, lab_study

from shared_autonomy.console import Console, build_console
from shared_autonomy.store import read_study_frames
from shared_autonomy.study.procedure import ProcedureConfig, experiment_order

EXPERIMENTS = ("EXP-4", "EXP-5")
PROCEDURE = ProcedureConfig(order="latin", gate="participant", practice=1)
FORBIDDEN = re.compile(
    r"EXP-?\d|\bexperiment\b|SHFT|LHFT|π|\bLH\b|LH step|posterior|\bprior\b|\bpolicy\b|"
    r"report|warm-up|\bR[1-4]\b|next_best|autonomy",
    re.IGNORECASE,
)
"""What a participant must never read: the condition, the method's words, the report."""


NEXT = """async ([name, old]) => {
  if (name !== null) {
    const button = document.querySelector(`button[data-button="${name}"]`);
    if (button.disabled) throw new Error(`${name} is off: ${button.title}`);
    button.click();  // its own handler, without Playwright's actionability waits
  }
  const c = window.saConsole;
  const settled = () => {
    const s = c.state;
    if (!s || !c.you || !c.you.greeted) return false;
    if (s.prompt) return s.prompt.id !== old;
    return ["gate", "questionnaire", "done", "error"].includes(s.phase) && s.version !== old;
  };
  for (let i = 0; i < 4000 && !settled(); i += 1) await new Promise((r) => setTimeout(r, 5));
  return { text: document.body.innerText, state: c.state,
           links: document.querySelectorAll("a[href*='report']").length };
}"""
"""Press ``name`` (``None``: nothing) and wait until the page shows a prompt other than
``old``, a gate, the questionnaire or the end; return what the page shows."""


def blind_check(seen: dict[str, Any]) -> dict[str, Any]:
    """The page's visible text and the state it was sent name no condition and no method;
    returns the state."""
    state = seen["state"]
    assert state["phase"] != "error", state["message"]
    assert not FORBIDDEN.search(seen["text"]), FORBIDDEN.search(seen["text"])
    values = " | ".join(strings({k: v for k, v in state.items() if k != "layout"}))
    assert not FORBIDDEN.search(values), FORBIDDEN.search(values)
    assert {"experiment", "experiment_info", "lh_step", "report"}.isdisjoint(state)
    assert seen["links"] == 0
    return state


def strings(value: Any) -> list[str]:
    """Every string value inside ``value`` (JSON), keys left out."""
    if isinstance(value, str):
        return [value]
    if isinstance(value, dict):
        return [s for v in value.values() for s in strings(v)]
    if isinstance(value, list):
        return [s for v in value for s in strings(v)]
    return []


def run_participant(
    page: Any, dashboard: Any, console: Console, paused_once: list[bool]
) -> list[str]:
    """Click through every prompt, gate and questionnaire as a participant; return the
    conditions the dashboard showed, in order of appearance."""
    page.goto(console.url)
    page.wait_for_function("() => window.saConsole && window.saConsole.state")
    dashboard.goto(console.settings.experimenter_url)
    dashboard.wait_for_function("() => window.saDashboard && window.saDashboard.state")
    assert page.get_by_role("heading", name="Your task").is_visible()
    assert "collects the objects one at a time" in page.inner_text("#briefing")
    shown: list[str] = []
    part = None
    press: str | None = None
    old: int | None = None
    for _ in range(2000):
        state = blind_check(page.evaluate(NEXT, [press, old]))
        press, old = None, None
        if state["progress"] != part:  # a new run: what does the dashboard say it is?
            part = state["progress"]
            dashboard.wait_for_function(
                "part => window.saDashboard.state.progress"
                " && window.saDashboard.state.progress.part === part",
                arg=part["part"],
            )
            shown.append(dashboard.inner_text("#experiment"))
        phase = state["phase"]
        if phase == "done":
            return shown
        if phase == "gate":
            button = page.get_by_role("button", name="Continue", exact=True)
            page.wait_for_function("() => !document.querySelector('#btn-continue').disabled")
            button.click()
            page.wait_for_function("() => window.saConsole.state.phase !== 'gate'")
        elif phase == "questionnaire":
            assert page.inner_text("#questionnaire-title") == "About this part"
            for item in range(1, 6):
                page.locator(f"input[name='item-{item}'][value='4']").check()
            page.get_by_role("button", name="Submit answers").click()
            page.wait_for_function("() => window.saConsole.state.phase !== 'questionnaire'")
        elif state["prompt"] is not None:
            if not paused_once:  # the dashboard pauses the participant once, then resumes
                pause_and_resume(page, dashboard)
                paused_once.append(True)
            press, old = choose_press(state), state["prompt"]["id"]
    raise AssertionError("the participant did not finish")


def pause_and_resume(page: Any, dashboard: Any) -> None:
    dashboard.get_by_role("button", name="Pause").click()
    page.locator("#paused").wait_for(state="visible")
    page.wait_for_function("() => document.querySelector('#btn-good').disabled")
    assert page.inner_text("#instruction") == "Paused: please wait."
    dashboard.wait_for_function("() => window.saDashboard.state.paused")
    assert "PAUSED" in dashboard.inner_text("#progress")
    dashboard.get_by_role("button", name="Resume").click()
    page.locator("#paused").wait_for(state="hidden")


def test_two_participants_run_a_counterbalanced_study_on_a_blinded_page(
    policy_file: str, tmp_path: Path, new_page: Any
) -> None:
    config = replace(lab_study(policy_file, EXPERIMENTS, episodes=2), procedure=PROCEDURE)
    db = tmp_path / "study.sqlite"
    page, dashboard = new_page(), new_page()
    seen: dict[str, list[str]] = {}
    paused: list[bool] = []
    for participant in ("H01", "H02"):
        console = build_console(config, db, participant, port=0).start()
        try:
            seen[participant] = run_participant(page, dashboard, console, paused)
            if participant == "H02":
                link = dashboard.get_by_role("link", name="Open the analysis report")
                link.wait_for(state="visible")  # the report: on the dashboard only
                assert page.locator("a[href*='report']").count() == 0
        finally:
            console.stop()
    orders = {p: experiment_order(EXPERIMENTS, i, "latin") for i, p in enumerate(seen)}
    assert orders["H01"] != orders["H02"]  # counterbalanced
    for participant, conditions in seen.items():
        practice = "practice (with EXP-5's channels)"
        assert conditions == [practice, *orders[participant]], (participant, conditions)

    frames = read_study_frames(str(db))
    runs, episodes = frames["runs"], frames["episodes"]
    for participant, order in orders.items():
        mine = episodes[episodes.participant == participant]
        assert set(mine.experiment) == {"practice", *EXPERIMENTS}
        positions = runs[runs.participant == participant].set_index("experiment").position
        assert [positions[e] for e in order] == [0, 1] and positions["practice"] == -1
    steps = frames["steps"]
    assert episodes.success.any()  # the participant steered the robot to the end
    assert steps.decision_s.notna().all() and (steps.decision_s >= 0).all()
    assert steps.shown_wall.notna().all() and steps.shown_s.notna().all()
