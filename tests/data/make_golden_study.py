"""Record the small study that pins the figures across refactors (tests/data/golden_study/).

Issue 16 restructures the package without changing anything a user sees. This script ran
once on main *before* the restructure (commit 83c8116); the test
``tests/study/test_golden_study.py`` reruns the same study and compares every episode
metric, every long-horizon update's statistics, every step's action, rewards and
probabilities and every questionnaire answer with what was recorded here. Renamed columns
are mapped by the test, never by re-recording: rerun this only when a change is *meant* to
move the figures, and say so in the CHANGELOG. ``golden_study/study.toml`` holds the
settings of the recording whose defaults have changed since (the simulated population and the
shared PPO's KL stop), and ``golden_study/pi0.pt`` the shipped π0 of the recording (replaced
since by one whose start prior is the paper's); the test passes them with ``--study`` and
``--policy``, so a new default does not call for a new recording.

Re-recorded (session 20) when the simulated operator's model changed on purpose: the trip to
storage after a grab is a new plan, and a step onto another object is never the person's own
(CHANGELOG, "Fixed"); with the old ``operators/simulated.py`` the recording still passed.

    python tests/data/make_golden_study.py            # writes tests/data/golden_study/*.csv
"""

from __future__ import annotations

import csv
import json
import subprocess
import sys
import tempfile
from pathlib import Path

STUDY = ["--participants", "2", "--episodes", "3", "--experiments", "1,4,5", "--seed", "7"]
"""The study: 2 people × EXP-1, EXP-4, EXP-5 × 3 episodes, seed 7 (about 3 s)."""
VOLATILE = {"elapsed_s", "started_at", "finished_at", "duration_s", "stats", "step_id"}
"""Columns that hold wall-clock times or database ids, not figures."""
TABLES = ("episodes", "updates", "steps", "questionnaire")


def record(out: Path) -> dict[str, int]:
    """Run the study with the installed package; write its export's figures to ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    rows: dict[str, int] = {}
    with tempfile.TemporaryDirectory() as tmp:
        cli = [sys.executable, "-m", "shared_autonomy"]
        db, export = str(Path(tmp) / "study.sqlite"), Path(tmp) / "export"
        settings = ["--study", str(out / "study.toml"), "--policy", str(out / "pi0.pt")]
        run = [*cli, "study", *STUDY, *settings, "--db", db, "--no-analysis", "--quiet"]
        subprocess.run(run, check=True)
        subprocess.run([*cli, "export", db, "--out", str(export)], check=True)
        for name in TABLES:
            with (export / f"{name}.csv").open(newline="") as f:
                reader = csv.DictReader(f)
                kept = [c for c in reader.fieldnames or () if c not in VOLATILE]
                table = [[row[c] for c in kept] for row in reader]
            with (out / f"{name}.csv").open("w", newline="") as f:
                writer = csv.writer(f)
                writer.writerow(kept)
                writer.writerows(table)
            rows[name] = len(table)
    (out / "study.json").write_text(json.dumps({"arguments": STUDY}) + "\n")
    return rows


if __name__ == "__main__":
    target = Path(__file__).with_name("golden_study")
    recorded = record(target)
    print(f"wrote {target}: " + ", ".join(f"{k} {n} rows" for k, n in recorded.items()))
