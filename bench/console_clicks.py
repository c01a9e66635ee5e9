"""A click on the blinded participant's page → the next prompt drawn, in a real browser, beside
the same answers inside the console's process.

Setup, all on 127.0.0.1: the console (``build_console``) on the default study's ``paper``
layout and shipped π0, EXP-1..EXP-5 × ``--episodes`` episodes, a fresh database (every step
committed as a person's is), the participant's page in headless Chromium (Debian's, driven by
Playwright). The participant heads for the nearest standing object (then storage): Good for a
proposal that approaches it, else Override (Bad where nothing is left to override); at an open
direct-action window the first direction that approaches it (not the one just overridden),
else Continue, at most 12 clicks a second (:data:`CLICK_PERIOD_S`). A click's latency is
measured in the page: from the button's ``click()`` to
the moment the page has drawn the next state (its ``data-prompt`` or ``data-phase`` changes:
the answer went over the WebSocket, the robot moved, the step was committed, the next decision
was made and pushed, and the page rendered it). Clicks that end an episode are not counted (the
long-horizon update follows them).

Beside it, the same study and answers in this process through the console's operator
(``WebOperator.press`` → the next prompt's snapshot): the part of a click that is not the
browser, the socket and the drawing.

Target (issue 15): click → next prompt p99 ≤ 50 ms in the blinded page.

``--json`` prints one object on the last line: ``clicks``, ``page_p50_ms``, ``page_p95_ms``,
``page_p99_ms``, ``inprocess_p50_ms``, ``inprocess_p99_ms``, ``target_p99_ms``, ``met``.

    python bench/console_clicks.py [--quick] [--json] [--episodes N]
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from shared_autonomy.console import Console, build_console
from shared_autonomy.study import StudyConfig

TARGET_P99_MS = 50.0
CHROMIUM = "/usr/bin/chromium"
DIRECTIONS = ("Left", "Right", "Forward", "Back")
DELTAS = ((0, 1), (0, -1), (1, 0), (-1, 0))
ENDED = ("learning", "gate", "questionnaire", "report", "done", "error", "closed")

CLICK = """async ([name, old]) => {
  const body = document.body;
  const button = document.querySelector(`button[data-button="${name}"]`);
  const ended = ["learning", "gate", "questionnaire", "report", "done", "error", "closed"];
  const moved = () => (body.dataset.prompt !== "" && body.dataset.prompt !== String(old))
    || ended.includes(body.dataset.phase);
  const drawn = new Promise((resolve, reject) => {
    const observer = new MutationObserver(() => {
      if (moved()) { observer.disconnect(); resolve(performance.now()); }
    });
    const fail = () => { observer.disconnect(); reject(new Error(`no next state after ${name}`)); };
    setTimeout(fail, 10000);
    observer.observe(body, { attributes: true, attributeFilter: ["data-prompt", "data-phase"] });
  });
  const start = performance.now();
  button.click();
  return (await drawn) - start;
}"""


def choose(state: dict[str, Any]) -> str:
    """The participant's press at the open prompt (see the module docstring)."""
    prompt, world = state["prompt"], state["world"]
    goal = _goal(world)
    if prompt["moment"] == "proposal":
        if _approaches(world, prompt["proposal"], goal):
            return "Good"
        return "Override" if prompt["allowed"]["override"] else "Bad"
    if prompt["allowed"]["direct"]:
        for action in range(4):
            open_ = world["mask"][action] and action not in prompt["overridden"]
            if open_ and _approaches(world, action, goal):
                return DIRECTIONS[action]
    return "Continue"


def _goal(world: dict[str, Any]) -> tuple[int, int]:
    r, t = world["cell"]
    if world["carried"] >= world["capacity"] or not world["remaining"]:
        return (int(world["storage"][0]), int(world["storage"][1]))
    cells = [(int(c[0]), int(c[1])) for c in world["remaining"]]
    return min(cells, key=lambda c: abs(c[0] - r) + abs(c[1] - t))


def _approaches(world: dict[str, Any], action: int, goal: tuple[int, int]) -> bool:
    (r, t), (dr, dt) = world["cell"], DELTAS[action]
    return bool(abs(r + dr - goal[0]) + abs(t + dt - goal[1]) < abs(r - goal[0]) + abs(t - goal[1]))


CLICK_PERIOD_S = 1 / 12
"""Clicks are at least this far apart (12 a second at most): the console refuses a page's
messages beyond 20 a second (bursts of 40), and a person never clicks faster than a few a
second; clicked as fast as the page answers (about 60 a second), one was dropped within a
hundred clicks and the run stalled. The latency is timed from the click, so the pacing is
not in it."""


def study(episodes: int) -> StudyConfig:
    return StudyConfig(name="console-clicks", participants=1, episodes=episodes)


def in_the_browser(console: Console) -> list[float]:
    """Click through every prompt on the participant's page; the latencies, ms."""
    from playwright.sync_api import sync_playwright

    times: list[float] = []
    last = -math.inf
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(
            executable_path=CHROMIUM, headless=True, args=["--no-sandbox", "--disable-gpu"]
        )
        page = browser.new_page(viewport={"width": 1400, "height": 900})
        page.set_default_timeout(60_000)
        page.goto(console.url)
        while True:
            page.wait_for_function(
                """() => { const c = window.saConsole;
                  return c && c.state && c.you && c.you.control
                    && (c.state.prompt !== null
                        || ['gate', 'questionnaire', 'done', 'error'].includes(c.state.phase)); }"""
            )
            state = page.evaluate("window.saConsole.state")
            phase = state["phase"]
            if phase in ("done", "error"):
                assert phase == "done", state["message"]
                break
            if phase == "questionnaire":
                for item in range(1, 6):
                    page.locator(f"input[name='item-{item}'][value='4']").check()
                page.get_by_role("button", name="Submit answers").click()
                page.wait_for_function("() => window.saConsole.state.phase !== 'questionnaire'")
                continue
            old = state["prompt"]["id"]
            page.wait_for_function(  # the buttons are live (the previous answer has landed)
                'name => !document.querySelector(`button[data-button="${name}"]`).disabled',
                arg=choose(state),
            )
            wait = last + CLICK_PERIOD_S - time.monotonic()
            if wait > 0:  # paced as a person clicks, within the console's message rate limit
                time.sleep(wait)
            last = time.monotonic()
            elapsed = page.evaluate(CLICK, [choose(state), old])
            after = page.evaluate("window.saConsole.state")
            if after["prompt"] is not None or after["phase"] not in ENDED:
                times.append(float(elapsed))
        browser.close()
    return times


def in_process(console: Console) -> list[float]:
    """The same answers through ``WebOperator.press``; the latencies, ms."""
    op = console.operator
    times: list[float] = []
    done = threading.Event()
    version: list[int] = [0]
    changed = threading.Condition()

    def listen(snapshot: dict[str, Any]) -> None:
        with changed:
            version[0] = snapshot["version"]
            changed.notify_all()

    op.subscribe(listen)
    while not done.is_set():
        state = op.snapshot()
        phase = state["phase"]
        if phase in ("done", "error"):
            assert phase == "done", state["message"]
            break
        if phase == "questionnaire":
            op.submit_questionnaire(state["questionnaire"]["run"], [4] * 5)
            continue
        if state["prompt"] is None:
            with changed:
                changed.wait(0.05)
            continue
        old = state["prompt"]["id"]
        start = time.perf_counter()
        assert op.press(choose(state)) is None
        while True:
            now = op.snapshot()
            if (now["prompt"] or {}).get("id", old) != old or now["phase"] != "running":
                if now["prompt"] is not None and now["prompt"]["id"] != old:
                    times.append((time.perf_counter() - start) * 1000)
                break
            with changed:
                changed.wait(0.01)
    return times


def timed(drive: Any, config: StudyConfig, db: Path) -> list[float]:
    """``drive`` a fresh console of ``config`` on ``db`` (no report); its latencies, ms."""
    console = build_console(config, db, "B01", port=0, write_report=False).start()
    try:
        return list(drive(console))
    finally:
        console.stop()


def percentiles(values: list[float]) -> tuple[float, float, float]:
    p50, p95, p99 = np.percentile(values, [50, 95, 99]) if values else (np.nan,) * 3
    return float(p50), float(p95), float(p99)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--quick", action="store_true", help="one episode per experiment")
    parser.add_argument("--json", action="store_true", help="one JSON object on the last line")
    parser.add_argument("--episodes", type=int, default=2, help="episodes per experiment")
    args = parser.parse_args()
    if not Path(CHROMIUM).exists() and shutil.which("chromium") is None:
        print("console_clicks: Debian's chromium is missing (make test installs it)")
        return 2
    episodes = 1 if args.quick else args.episodes
    with tempfile.TemporaryDirectory() as folder:
        page, inproc = (
            timed(drive, study(episodes), Path(folder, f"{drive.__name__}.sqlite"))
            for drive in (in_the_browser, in_process)
        )
    p50, p95, p99 = percentiles(page)
    i50, i95, i99 = percentiles(inproc)
    met = p99 <= TARGET_P99_MS
    print(f"EXP-1..EXP-5 × {episodes} episodes, paper layout, shipped π0; ms")
    print(f"{'path':<28} {'clicks':>7} {'p50':>7} {'p95':>7} {'p99':>7}")
    print(f"{'blinded page (Chromium)':<28} {len(page):>7} {p50:>7.1f} {p95:>7.1f} {p99:>7.1f}")
    print(f"{'in process (press)':<28} {len(inproc):>7} {i50:>7.1f} {i95:>7.1f} {i99:>7.1f}")
    print(f"page / in process, p50: {p50 / i50:.1f}×")
    print(f"target: page p99 ≤ {TARGET_P99_MS:g} ms — {'met' if met else 'NOT met'}")
    if args.json:
        print(
            json.dumps(
                {
                    "clicks": len(page),
                    "page_p50_ms": p50,
                    "page_p95_ms": p95,
                    "page_p99_ms": p99,
                    "inprocess_p50_ms": i50,
                    "inprocess_p99_ms": i99,
                    "target_p99_ms": TARGET_P99_MS,
                    "met": met,
                }
            )
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
