"""Simulated episodes per second of the whole protocol, today's path beside the issue-17 one.

The full protocol of the default study — the `paper` layout, EXP-1..EXP-5 × 10 episodes, the
long-horizon update after every episode, every episode's metrics, update and checkpoint in
the study database — with its 10 simulated participants (500 episodes; ``--quick``: 2, 100),
run:

- **baseline**: the code as it was when issue 17 was filed (commit ``BASELINE``, extracted
  with ``git archive`` into a temporary folder; every protocol step its own transaction), in
  one process and with ``--workers 2``, as the issue measured it ("about 23 episodes/s on 2
  cores");
  both paths run the same protocol: a study file spells out today's defaults where the
  baseline's differ (the population, and the shared PPO's KL stop, whose absence since issue
  13 part 6 makes the updates take more epochs);
- **now**, ``--steps all`` (every step's records, in one transaction per episode) and
  ``--steps none`` (only what the tests read, what ``power --steps none`` stores), each in one
  process and with ``--workers 2``.

Each configuration runs ``--rounds`` times (default 3; ``--quick``: once), the rounds one
after another, every other one in reverse order (baseline first, then last), since this shared
machine's speed drifts by a fifth to a third within minutes: a configuration's figure is the
median of its rounds, its ratio to the baseline the median of its rounds' ratios to the
baseline of the same round *with the same number of workers* (2 workers against the
baseline's 2, 1 against its 1: the issue's 4× restates its 100 episodes/s on 2 cores against
its 23 on 2 cores). Each run is a fresh Python process, after a warm-up study in
that process (so numba's cache load and the imports are not timed; with ``--workers 2`` the
worker's start-up is timed, as the user waits for it: forked on Linux, a copy of the warm
process, it is up in milliseconds; spawned (``SHARED_AUTONOMY_START_METHOD=spawn``, or off
Linux) it imports and loads the kernels for some 5 s while the warm process runs runs).
Then (not with ``--quick``) the power analysis the issue names — 4 participant counts (6, 10,
16, 24) × 20 replicates of the default study, ``--steps none``, ``--workers 2`` — is timed on
its first 2 replicates through ``run_power`` itself (each replicate runs the largest count,
24 × 50 = 1,200 episodes, then its tests) and extrapolated to 20: the pool's start-up (2
workers, started as ``run_power`` starts them, loading the compiled kernels; timed beside
it) once, the rest × 10.

Targets (issue 17): ≥ 100 episodes/s on 2 cores with the database, ≥ 4× the baseline on 2
cores side by side (both judged on ``--steps all``, the default study's storage; the ``--steps
none`` figure is printed beside them), and that power analysis in ≤ 10 minutes.

``--json`` prints one object on the last line: ``episodes_per_s``, ``episodes_per_s_workers2``,
``baseline_episodes_per_s``, ``baseline_episodes_per_s_workers2``, ``steps_none_episodes_per_s``,
``steps_none_episodes_per_s_workers2`` (medians of the rounds), ``times_baseline`` and
``steps_none_times_baseline`` (2 workers against the baseline's 2: the ratios the verdict
reads), ``times_baseline_workers1`` (1 against 1; the ratios are ``null`` without git
history), ``power_projected_s`` (``null`` with ``--quick``).

    python bench/study_throughput.py [--quick] [--json] [--participants N] [--rounds N]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
from io import BytesIO
from pathlib import Path

from shared_autonomy.calibration.fragment import population_section
from shared_autonomy.operators import PopulationConfig
from shared_autonomy.sppo import SPPOConfig

BASELINE = "ea2ba95^"
"""The last commit before the fast path (ea2ba95 put a simulated episode in one transaction)."""
ROOT = Path(__file__).resolve().parent.parent
BASE_LABEL = "baseline (per-step commits)"
POWER_COUNTS, POWER_REPLICATES, POWER_TIMED = (6, 10, 16, 24), 20, 2
"""The power analysis the target names, and how many of its replicates the benchmark times."""

POWER = r"""
import json, sys, tempfile, time
from pathlib import Path
from shared_autonomy.pool import WorkerPool
from shared_autonomy.power import PowerConfig, run_power
from shared_autonomy.study.config import StudyConfig

def warm_up(folder):
    # What a pool worker pays before its first replicate: the imports, numba's cache load.
    from shared_autonomy.study.runner import run_study
    config = StudyConfig(participants=1, episodes=2, experiments=("EXP-1", "EXP-5"))
    run_study(config, Path(folder) / f"{time.perf_counter_ns()}.sqlite", steps="none")

if __name__ == "__main__":
    counts, timed = tuple(json.loads(sys.argv[1])), int(sys.argv[2])
    config = PowerConfig(participants=counts, replicates=timed, steps="none")
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        with WorkerPool(2) as pool:
            [f.result() for f in [pool.submit(warm_up, tmp) for _ in range(2)]]
        startup = time.perf_counter() - start
        start = time.perf_counter()
        run_power(config, Path(tmp) / "power", workers=2)
        wall = time.perf_counter() - start
    print(json.dumps({"wall_s": wall, "startup_s": startup}))
"""

MEASURE = r"""
import json, sys, tempfile, time, inspect
from pathlib import Path
from shared_autonomy.study import run_study
from shared_autonomy.study.config import load_study_config
participants, workers, steps = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
extra = {} if steps == "-" else {"steps": steps}
config = load_study_config(sys.argv[4]).with_overrides(participants=participants)
with tempfile.TemporaryDirectory() as tmp:
    warm = config.with_overrides(participants=1, episodes=2, experiments=("EXP-1", "EXP-5"))
    run_study(warm, Path(tmp) / "warm.sqlite", **extra)
    start = time.perf_counter()
    run_study(config, Path(tmp) / "study.sqlite", workers=workers, **extra)
    wall = time.perf_counter() - start
episodes = participants * len(config.experiments) * config.episodes
print(json.dumps({"episodes": episodes, "wall_s": wall}))
"""


def baseline_source(folder: Path) -> Path | None:
    """``src/`` of the baseline commit, extracted into ``folder``; ``None`` without history."""
    try:
        archive = subprocess.run(
            ["git", "-C", str(ROOT), "archive", "--format=tar", BASELINE, "src"],
            capture_output=True,
            check=True,
        ).stdout
    except (OSError, subprocess.CalledProcessError):
        return None
    with tarfile.open(fileobj=BytesIO(archive)) as tar:
        tar.extractall(folder, filter="data")
    return folder / "src"


def protocol_file(folder: Path) -> Path:
    """A study file spelling out today's defaults where the baseline's differ (its
    population, and the shared PPO's KL stop), so that both paths run the same protocol: the
    same people and the same update, whose epochs are much of an episode's cost."""
    path = folder / "protocol.toml"
    sppo = f"[sppo]\ntarget_kl = {SPPOConfig().target_kl!r}\n"  # repr(inf) is TOML's inf
    path.write_text(sppo + population_section(PopulationConfig()), encoding="utf-8")
    return path


def measure(
    source: Path, participants: int, workers: int, steps: str, protocol: Path
) -> dict[str, float]:
    env = {**os.environ, "PYTHONPATH": str(source)}
    done = subprocess.run(
        [sys.executable, "-c", MEASURE, str(participants), str(workers), steps, str(protocol)],
        capture_output=True,
        text=True,
        env=env,
        check=False,
    )
    if done.returncode != 0:
        raise SystemExit(f"measurement failed ({source}, {workers}, {steps}):\n{done.stderr}")
    figures: dict[str, float] = json.loads(done.stdout.strip().splitlines()[-1])
    figures["episodes_per_s"] = figures["episodes"] / figures["wall_s"]
    return figures


def power_wall(source: Path) -> tuple[float, float]:
    """Seconds of the target's power analysis, projected from its first replicates timed:
    the pool's start-up (measured beside them) once, the rest × replicates / timed; and the
    start-up itself."""
    env = {**os.environ, "PYTHONPATH": str(source)}
    args = [json.dumps(POWER_COUNTS), str(POWER_TIMED)]
    with tempfile.TemporaryDirectory() as tmp:  # spawned workers would re-import the script
        script = Path(tmp) / "power_wall.py"
        script.write_text(POWER, encoding="utf-8")
        done = subprocess.run(
            [sys.executable, str(script), *args],
            capture_output=True,
            text=True,
            env=env,
            check=False,
        )
    if done.returncode != 0:
        raise SystemExit(f"power measurement failed:\n{done.stderr}")
    figures = json.loads(done.stdout.strip().splitlines()[-1])
    wall, startup = float(figures["wall_s"]), float(figures["startup_s"])
    rest = max(wall - startup, 0.0)
    return startup + rest * POWER_REPLICATES / POWER_TIMED, startup


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="2 participants (100 episodes)")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON last")
    parser.add_argument("--participants", type=int, help="simulated participants (default 10)")
    parser.add_argument("--rounds", type=int, help="rounds of every configuration (default 3)")
    args = parser.parse_args()
    participants = args.participants or (2 if args.quick else 10)
    rounds = args.rounds or (1 if args.quick else 3)
    now = ROOT / "src"
    measured: dict[tuple[str, int], list[dict[str, float]]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        protocol = protocol_file(Path(tmp))
        old = baseline_source(Path(tmp))
        if old is None:
            print(f"(no git history: the baseline {BASELINE} is not measured)")
        paths = [] if old is None else [(BASE_LABEL, w, "-", old) for w in (1, 2)]
        paths += [(f"now, --steps {s}", w, s, now) for w in (1, 2) for s in ("all", "none")]
        for round_ in range(rounds):
            # Every other round in reverse order, so that a drift of the machine's speed
            # within a round weighs on the baseline and on the configurations alike.
            for label, workers, steps, source in paths if round_ % 2 == 0 else paths[::-1]:
                result = measure(source, participants, workers, steps, protocol)
                measured.setdefault((label, workers), []).append(result)
    rates = {key: [f["episodes_per_s"] for f in runs] for key, runs in measured.items()}
    rate = {key: statistics.median(each) for key, each in rates.items()}
    ratios = {  # each configuration against the baseline of its own round and worker count
        key: [r / b for r, b in zip(each, rates[(BASE_LABEL, key[1])], strict=True)]
        for key, each in rates.items()
        if (BASE_LABEL, key[1]) in rates
    }
    plural = "s" if rounds > 1 else ""
    print(f"simulated study throughput: default protocol, {participants} participants, "
          f"{rounds} round{plural} (medians; × base: the median of the rounds' ratios to "
          "their own baseline with as many workers)")  # fmt: skip
    print(f"{'path':<30}{'workers':>8}{'episodes':>10}{'wall s':>9}{'eps/s':>9}{'× base':>8}"
          "  eps/s each round")  # fmt: skip
    for key, runs in measured.items():
        label, workers = key
        wall = statistics.median(f["wall_s"] for f in runs)
        ratio = f"{statistics.median(ratios[key]):.2f}" if key in ratios else "-"
        each = ", ".join(f"{r:.1f}" for r in rates[key])
        print(f"{label:<30}{workers:>8}{int(runs[0]['episodes']):>10}{wall:>9.1f}"
              f"{rate[key]:>9.1f}{ratio:>8}  {each}")  # fmt: skip
    figures: dict[str, float | None] = {
        "episodes_per_s": rate[("now, --steps all", 1)],
        "episodes_per_s_workers2": rate[("now, --steps all", 2)],
        "baseline_episodes_per_s": rate.get((BASE_LABEL, 1)),
        "baseline_episodes_per_s_workers2": rate.get((BASE_LABEL, 2)),
        "steps_none_episodes_per_s": rate[("now, --steps none", 1)],
        "steps_none_episodes_per_s_workers2": rate[("now, --steps none", 2)],
        "times_baseline": median_ratio(ratios, "all", 2),
        "steps_none_times_baseline": median_ratio(ratios, "none", 2),
        "times_baseline_workers1": median_ratio(ratios, "all", 1),
    }
    startup: float | None = None
    if args.quick:
        figures["power_projected_s"] = None
    else:
        figures["power_projected_s"], startup = power_wall(now)
    best = max(rate[("now, --steps all", 1)], rate[("now, --steps all", 2)])
    print(f"target ≥ 100 episodes/s on 2 cores with the database: {best:.1f}, "
          f"{'met' if best >= 100 else 'NOT met'}")  # fmt: skip
    times, none_times = figures["times_baseline"], figures["steps_none_times_baseline"]
    if times is not None and none_times is not None:
        print(f"target ≥ 4× the baseline on 2 cores side by side: {times:.2f}×, "
              f"{'met' if times >= 4 else 'NOT met'} (in one process against the baseline's "
              f"one: {figures['times_baseline_workers1']:.2f}×)")  # fmt: skip
        fastest = max(rate[("now, --steps none", 1)], rate[("now, --steps none", 2)])
        print(f"  (with --steps none, what a power replicate stores: {fastest:.1f} episodes/s, "
              f"{none_times:.2f}× on 2 cores)")  # fmt: skip
    projected = figures["power_projected_s"]
    if projected is not None:
        verdict = "met" if projected <= 600 else "NOT met"
        print(f"power analysis (4 counts × 20 replicates, --steps none, --workers 2), its first "
              f"{POWER_TIMED} replicates timed × {POWER_REPLICATES // POWER_TIMED} (the pool's "
              f"start-up, {startup:.1f} s, once): {projected / 60:.1f} min, target ≤ 10 min: "
              f"{verdict}")  # fmt: skip
    if args.json:
        print(json.dumps({k: None if v is None else round(v, 2) for k, v in figures.items()}))


def median_ratio(
    ratios: dict[tuple[str, int], list[float]], steps: str, workers: int
) -> float | None:
    """The median over the rounds of ``--steps steps`` with ``workers`` workers' ratio to the
    round's baseline with as many; ``None`` without the baseline."""
    each = ratios.get((f"now, --steps {steps}", workers))
    return statistics.median(each) if each else None


if __name__ == "__main__":
    main()
