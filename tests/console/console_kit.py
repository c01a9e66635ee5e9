"""Helpers of the console tests: the tiny study, the HTTP API, driving the page like a person."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import httpx

from shared_autonomy.channels import Prompt, Signals
from shared_autonomy.console import Console
from shared_autonomy.operators import ScriptedOperator
from shared_autonomy.study import StudyConfig

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
ARTIFACTS = Path(__file__).parent / "artifacts"
DELTAS = {0: (0, 1), 1: (0, -1), 2: (1, 0), 3: (-1, 0)}  # L, R, F, B


def lab_study(policy_file: str, experiments: tuple[str, ...], episodes: int = 1) -> StudyConfig:
    return StudyConfig(
        name="console-test",
        layout="lab",
        policy=policy_file,
        experiments=experiments,
        participants=1,
        episodes=episodes,
    )


def api_state(console: Console) -> dict[str, Any]:
    """The console's full state, as the experimenter's dashboard sees it."""
    base = f"http://127.0.0.1:{console.settings.port}"
    response = httpx.get(
        f"{base}/api/experimenter/state",
        headers={"X-Console-Token": console.settings.experimenter_token},
        timeout=10,
    )
    response.raise_for_status()
    data: dict[str, Any] = response.json()
    return data


def participant_state(console: Console) -> dict[str, Any]:
    """The blinded state the participant's page is sent."""
    base = f"http://127.0.0.1:{console.settings.port}"
    response = httpx.get(
        f"{base}/api/state", headers={"X-Console-Token": console.settings.token}, timeout=10
    )
    response.raise_for_status()
    data: dict[str, Any] = response.json()
    return data


# --------------------------------------------------------------------------- driving the page


def page_state(page: Any) -> dict[str, Any]:
    state: dict[str, Any] = page.evaluate("window.saConsole.state")
    return state


def open_console(page: Any, console: Console) -> dict[str, Any]:
    page.goto(console.url)
    page.wait_for_function(
        "() => window.saConsole && window.saConsole.state && window.saConsole.you"
    )
    return wait_settled(page, None)


def wait_settled(page: Any, old_prompt: int | None) -> dict[str, Any]:
    """Wait until a prompt other than ``old_prompt`` is open, or the episode is over, as the
    console sees this tab after its hello (the state sent on connecting precedes it).

    Any phase after an episode counts, the gate included: the page is sent the newest
    state, so a short "learning" phase may never reach it."""
    page.wait_for_function(
        """old => {
            const s = window.saConsole.state;
            if (!s || !window.saConsole.you.greeted) return false;
            if (s.prompt) return s.prompt.id !== old;
            return ["learning", "gate", "questionnaire", "report", "done", "error", "closed"]
                .includes(s.phase);
        }""",
        arg=old_prompt,
    )
    return page_state(page)


def press(page: Any, name: str, key: str | None = None) -> dict[str, Any]:
    """Press a button (by its accessible name, or its keyboard key) and wait for the next state."""
    state = page_state(page)
    old = state["prompt"]["id"] if state["prompt"] else None
    if key is None:
        page.get_by_role("button", name=name, exact=True).click()
    else:
        page.keyboard.press(key)
    return wait_settled(page, old)


def goal_of(world: dict[str, Any]) -> tuple[int, int]:
    """Where a participant heading for the nearest object (then storage) goes."""
    cell = tuple(world["cell"])
    if world["carried"] >= world["capacity"] or not world["remaining"]:
        return tuple(world["storage"])  # type: ignore[return-value]
    return min(
        (tuple(c) for c in world["remaining"]),
        key=lambda c: abs(c[0] - cell[0]) + abs(c[1] - cell[1]),
    )  # type: ignore[return-value]


def toward(world: dict[str, Any], goal: tuple[int, int]) -> int:
    """The permissible action that brings the end-effector closest to ``goal``."""
    r, t = world["cell"]

    def distance(action: int) -> int:
        dr, dt = DELTAS[action]
        return abs(r + dr - goal[0]) + abs(t + dt - goal[1])

    return min((a for a in range(4) if world["mask"][a]), key=distance)


def approaches(world: dict[str, Any], action: int, goal: tuple[int, int]) -> bool:
    r, t = world["cell"]
    dr, dt = DELTAS[action]
    before = abs(r - goal[0]) + abs(t - goal[1])
    return abs(r + dr - goal[0]) + abs(t + dt - goal[1]) < before


def choose_press(state: dict[str, Any]) -> str:
    """A participant heading for the nearest object (then storage): Good for a step towards
    it, else Override (Bad where nothing is left to override); their own step where a
    direction is open (not the one just overridden), else Continue."""
    prompt, world = state["prompt"], state["world"]
    goal = goal_of(world)
    if prompt["moment"] == "proposal":
        if approaches(world, prompt["proposal"], goal):
            return "Good"
        return "Override" if prompt["allowed"]["override"] else "Bad"
    if prompt["allowed"]["direct"]:
        for action in range(4):
            open_ = world["mask"][action] and action not in prompt["overridden"]
            if open_ and approaches(world, action, goal):
                return ("Left", "Right", "Forward", "Back")[action]
    return "Continue"


def step_rows(db: str) -> list[dict[str, Any]]:
    """Every stored protocol record, finished episodes or not, in step order."""
    from sqlalchemy import select

    from shared_autonomy.store import StudyStore, schema

    store = StudyStore(db)
    try:
        with store.session() as s:
            rows = s.scalars(select(schema.Step).order_by(schema.Step.episode_id, schema.Step.step))
            return [
                {
                    c: getattr(row, c)
                    for c in (
                        "step",
                        "source",
                        "action",
                        "rating",
                        "override",
                        "direct_action",
                    )
                }
                for row in rows
            ]
    finally:
        store.close()


class Interrupted(Exception):
    """The console stopping (a crash, Ctrl-C, a power cut)."""


class StopsAfter(ScriptedOperator):
    """Answers ``prompts`` prompts as a scripted person (each committed), then the console
    stops: :class:`Interrupted` from the next one."""

    def __init__(self, prompts: int) -> None:
        super().__init__()
        self.left = prompts

    def respond(self, prompt: Prompt) -> Signals:
        if self.left == 0:
            raise Interrupted
        self.left -= 1
        return super().respond(prompt)
