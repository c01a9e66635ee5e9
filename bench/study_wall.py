"""Wall time of the default study end to end (study + analysis), serial and with 2 workers.

The default study is the paper's: 10 simulated participants × EXP-1..EXP-5 × 10 episodes on
the `paper` layout from the shipped base policy, then the analysis (tables, figures,
report). Target: ≤ 60 s on a 2-core machine. ``--quick`` runs 2 participants × 3 episodes.

A warm-up study (2 participants, EXP-1 and EXP-5, one episode, and its analysis) runs first,
untimed, in the same process: whichever study ran first paid the imports, numba's cache load
and the analysis's first figures (1–1.4 s here, and some 12 s with an empty numba cache),
which made the serial run look slower than ``--workers 2`` by that much.

    python bench/study_wall.py [--quick] [--json] [--policy CHECKPOINT]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from shared_autonomy.analysis import analyze, load_study
from shared_autonomy.study import StudyConfig, run_study

TARGET_S = 60.0


def one_study(config: StudyConfig, workers: int, folder: Path) -> float:
    db = folder / f"study-w{workers}.sqlite"
    start = time.perf_counter()
    run_study(config, db, workers=workers)
    analyze(load_study(str(db)), folder / f"report-w{workers}")
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="2 participants × 3 episodes")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON last")
    parser.add_argument("--policy", default="base", help="base policy (default: the shipped one)")
    args = parser.parse_args()
    config = StudyConfig(policy=args.policy)
    if args.quick:
        config = config.with_overrides(participants=2, episodes=3)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        warm = config.with_overrides(participants=2, episodes=1, experiments=("EXP-1", "EXP-5"))
        one_study(warm, 1, folder / "warm-up")
        figures = {
            "serial_s": one_study(config, 1, folder),
            "workers2_s": one_study(config, 2, folder),
        }
    size = f"{config.participants} participants × {len(config.experiments)} experiments"
    print(f"study wall time, {size} × {config.episodes} episodes, with analysis")
    print(f"{'configuration':<14}{'wall s':>10}{'× serial':>10}")
    for key, label in (("serial_s", "serial"), ("workers2_s", "--workers 2")):
        print(f"{label:<14}{figures[key]:>10.1f}{figures['serial_s'] / figures[key]:>10.2f}")
    if not args.quick:
        best = min(figures.values())
        verdict = "met" if best <= TARGET_S else "NOT met"
        print(f"target ≤ {TARGET_S:.0f} s for the default study: {verdict}")
    if args.json:
        print(json.dumps({k: round(v, 2) for k, v in figures.items()}))


if __name__ == "__main__":
    main()
