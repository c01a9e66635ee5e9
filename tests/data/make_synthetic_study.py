"""Make the fixed synthetic study the analysis tests run on (tests/data/synthetic_study/).

Ten participants × five experiments × LH steps 0..9, drawn from a fixed seed, shaped like
the paper's study: EXP-5 (SHFT) starts better, the others catch up over long-horizon
fine-tuning, participants differ in a shared offset. The questionnaire has Table 3's five
items on a 7-point scale (marked synthetic). The steps hold one SHFT step with the numbers
of paper §7.1 (Figure 9) among autonomous steps.

The values are not meant to match the paper; they give the tests real, non-degenerate data.
The folder keeps the headers exports had before issue 16's vocabulary (``overrides``, today
``override_rate``), so that the analysis tests read an old export folder.

    python tests/data/make_synthetic_study.py [OUT_DIR]    # default: tests/data/synthetic_study
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd

SEED = 20250
EXPERIMENTS = ("EXP-1", "EXP-2", "EXP-3", "EXP-4", "EXP-5")
DESCRIPTIONS = (
    "LHFT; override without direct action (R1, R4)",
    "EXP-1 + satisfaction feedback (R3)",
    "EXP-2 + direct action after override (R2, R4 w/ aH)",
    "EXP-3 + direct action after each unloading",
    "EXP-4 + short-horizon fine-tuning (SHFT)",
)
PARTICIPANTS = tuple(f"P{i:02d}" for i in range(1, 11))
LH_STEPS = range(10)
# (start, end) of each metric's mean per experiment over LH steps 0..9.
START = {
    "satisfaction": (0.42, 0.52, 0.49, 0.54, 0.77),
    "overrides": (0.075, 0.10, 0.13, 0.12, 0.01),
    "task_return": (0.047, 0.068, 0.067, 0.067, 0.091),
    "episode_length": (17.5, 17.0, 16.9, 17.4, 12.4),
}
END = {
    "satisfaction": (0.70, 0.56, 0.55, 0.71, 0.74),
    "overrides": (0.03, 0.05, 0.05, 0.04, 0.01),
    "task_return": (0.054, 0.070, 0.072, 0.075, 0.078),
    "episode_length": (14.0, 14.5, 14.0, 13.5, 12.5),
}
NOISE = {"satisfaction": 0.05, "overrides": 0.02, "task_return": 0.008, "episode_length": 1.5}
PERSON = {"satisfaction": 0.04, "overrides": 0.01, "task_return": 0.005, "episode_length": 1.0}
LIKERT_MEAN = (3.6, 4.1, 4.5, 3.9, 5.2)


def episodes(rng: np.random.Generator) -> pd.DataFrame:
    offset = {p: rng.normal() for p in PARTICIPANTS}
    rows = []
    for participant in PARTICIPANTS:
        for k, experiment in enumerate(EXPERIMENTS):
            for step in LH_STEPS:
                progress = 1.0 - np.exp(-step / 3.0)
                row: dict[str, object] = {
                    "participant": participant,
                    "experiment": experiment,
                    "lh_step": step,
                }
                for metric, start in START.items():
                    mean = start[k] + (END[metric][k] - start[k]) * progress
                    value = mean + PERSON[metric] * offset[participant]
                    value += NOISE[metric] * rng.normal()
                    row[metric] = value
                row["satisfaction"] = round(float(np.clip(row["satisfaction"], 0, 1)), 4)
                row["overrides"] = round(float(np.clip(row["overrides"], 0, 1)), 4)
                row["task_return"] = round(float(row["task_return"]), 5)
                row["episode_length"] = max(8, round(float(row["episode_length"])))
                row["success"] = True
                rows.append(row)
    return pd.DataFrame(rows)


def questionnaire(rng: np.random.Generator) -> pd.DataFrame:
    rows = []
    for participant in PARTICIPANTS:
        person = rng.normal(0, 0.6)
        for k, experiment in enumerate(EXPERIMENTS):
            latent = LIKERT_MEAN[k] + person + rng.normal(0, 0.7)
            for item in range(1, 6):
                score = int(np.clip(round(latent + rng.normal(0, 0.45)), 1, 7))
                rows.append(
                    {
                        "participant": participant,
                        "experiment": experiment,
                        "item": item,
                        "score": score,
                        "synthetic": True,
                    }
                )
    return pd.DataFrame(rows)


def steps(rng: np.random.Generator) -> pd.DataFrame:
    rows = []
    for experiment in EXPERIMENTS:
        for step in range(6):
            row: dict[str, object] = {
                "participant": "P01",
                "experiment": experiment,
                "lh_step": 1,
                "step": step,
                "source": "autonomy",
                "action": int(rng.integers(4)),
            }
            if experiment == "EXP-5" and step == 2:
                # Paper §7.1: s0 = [0, 0], aH = L, goal [1, 1].
                prior = (0.142, 0.673, 0.087, 0.098)
                likelihood = (0.495, 0.009, 0.495, 0.0)
                posterior = (0.589, 0.051, 0.36, 0.0)
                row.update(source="shft", action=0, goal_r=1, goal_theta=1)
                for a in range(4):
                    row[f"prior_{a}"] = prior[a]
                    row[f"likelihood_{a}"] = likelihood[a]
                    row[f"posterior_{a}"] = posterior[a]
            rows.append(row)
    columns = ["participant", "experiment", "lh_step", "step", "source", "action"]
    columns += [f"{k}_{a}" for k in ("prior", "likelihood", "posterior") for a in range(4)]
    return pd.DataFrame(rows).reindex(columns=[*columns, "goal_r", "goal_theta"])


def study() -> dict[str, object]:
    return {
        "experiments": [
            {"name": n, "description": d} for n, d in zip(EXPERIMENTS, DESCRIPTIONS, strict=True)
        ],
        "reference": "EXP-5",
        "settings": {
            "kind": "synthetic test data (tests/data/make_synthetic_study.py)",
            "seed": SEED,
            "participants": len(PARTICIPANTS),
            "episodes_per_experiment": len(LH_STEPS),
            "reward_weights": [1, 4, 8, 16],
        },
    }


def make(out_dir: Path) -> None:
    """Write episodes.csv, questionnaire.csv, steps.csv and study.json into ``out_dir``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(SEED)
    episodes(rng).to_csv(out_dir / "episodes.csv", index=False)
    questionnaire(rng).to_csv(out_dir / "questionnaire.csv", index=False)
    steps(rng).to_csv(out_dir / "steps.csv", index=False)
    (out_dir / "study.json").write_text(json.dumps(study(), indent=2) + "\n", encoding="utf-8")


if __name__ == "__main__":
    make(Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).parent / "synthetic_study")
