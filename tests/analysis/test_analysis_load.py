"""The loading boundary: CSV, export directory, database (through shared_autonomy.store)."""

from __future__ import annotations

import dataclasses
import json
import shutil
import sys
import types
from pathlib import Path

import pandas as pd
import pytest

from shared_autonomy.analysis import StudyData, compute_stats, load_study
from shared_autonomy.analysis.data import OLD_HEADERS
from shared_autonomy.analysis.load import EPISODE_COLUMNS
from shared_autonomy.analysis.stats_json import json_ready, stats_entries
from shared_autonomy.errors import ConfigError

STUDY = Path(__file__).resolve().parents[1] / "data" / "synthetic_study"


def test_episode_csv_alone() -> None:
    data = load_study(STUDY / "episodes.csv")
    assert data.experiments == ("EXP-1", "EXP-2", "EXP-3", "EXP-4", "EXP-5")
    assert data.reference == "EXP-5"
    assert data.participants == tuple(f"P{i:02d}" for i in range(1, 11))
    assert data.lh_steps == tuple(range(10))
    assert len(data.episodes) == 500 and data.questionnaire.empty and data.steps is None
    assert data.episodes["success"].dtype == bool


def test_export_directory_with_study_json() -> None:
    data = load_study(STUDY)
    assert data.descriptions["EXP-5"] == "EXP-4 + short-horizon fine-tuning (SHFT)"
    assert data.settings["seed"] == 20250
    assert len(data.questionnaire) == 250 and bool(data.questionnaire["synthetic"].all())
    assert data.steps is not None and (data.steps["source"] == "shft").sum() == 1


def test_questionnaire_csv_is_added(tmp_path: Path) -> None:
    answers = pd.read_csv(STUDY / "questionnaire.csv")
    answers[answers["participant"] != "P01"].to_csv(tmp_path / "q.csv", index=False)
    data = load_study(STUDY / "episodes.csv", tmp_path / "q.csv")
    assert len(data.questionnaire) == 225
    assert data.participants[0] == "P01"  # still there through the episodes


def test_experiment_order_follows_study_json_and_names_are_free(tmp_path: Path) -> None:
    episodes = pd.read_csv(STUDY / "episodes.csv")
    names = {f"EXP-{k}": n for k, n in enumerate(["zeta", "alpha", "mu", "beta", "omega"], 1)}
    episodes["experiment"] = episodes["experiment"].map(names)
    episodes.to_csv(tmp_path / "episodes.csv", index=False)
    (tmp_path / "study.json").write_text(
        '{"experiments": ["zeta", "alpha", "mu", "beta", "omega"], "reference": "mu"}'
    )
    data = load_study(tmp_path)
    assert data.experiments == ("zeta", "alpha", "mu", "beta", "omega")
    assert data.reference == "mu" and data.settings == {}


def test_natural_order_without_study_json() -> None:
    frame = pd.read_csv(STUDY / "episodes.csv")
    frame["experiment"] = frame["experiment"].str.replace("EXP-5", "EXP-10")
    assert StudyData.from_frames(frame).experiments[-1] == "EXP-10"


def test_missing_column_names_it(tmp_path: Path) -> None:
    pd.read_csv(STUDY / "episodes.csv").drop(columns="overrides").to_csv(
        tmp_path / "e.csv", index=False
    )
    with pytest.raises(ConfigError, match=r"\['override_rate'\].*" + ", ".join(EPISODE_COLUMNS)):
        load_study(tmp_path / "e.csv")


def test_non_numeric_value_names_row_and_column() -> None:
    frame = pd.read_csv(STUDY / "episodes.csv")
    frame["task_return"] = frame["task_return"].astype(object)
    frame.loc[3, "task_return"] = "lots"
    with pytest.raises(ConfigError, match=r"'task_return' must be numeric, got 'lots' in row 3"):
        StudyData.from_frames(frame)


def test_duplicate_episode_is_an_error() -> None:
    frame = pd.read_csv(STUDY / "episodes.csv")
    with pytest.raises(ConfigError, match=r"\(P01, EXP-1, 0\)"):
        StudyData.from_frames(pd.concat([frame, frame.iloc[:1]]))


def test_unknown_reference_and_unlisted_experiment() -> None:
    frame = pd.read_csv(STUDY / "episodes.csv")
    with pytest.raises(ConfigError, match="reference experiment 'EXP-9'"):
        StudyData.from_frames(frame, reference="EXP-9")
    with pytest.raises(ConfigError, match=r"\['EXP-5'\] appear in the data"):
        StudyData.from_frames(frame, experiments=["EXP-1", "EXP-2", "EXP-3", "EXP-4"])


@pytest.mark.parametrize("bad", ["nowhere.csv", "nowhere_dir"])
def test_missing_input(bad: str, tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="does not exist"):
        load_study(tmp_path / bad)


def test_directory_without_episodes(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"has no episodes\.csv"):
        load_study(tmp_path)


@pytest.mark.parametrize("name", ["study.sqlite", "study.db", "postgresql://host/study"])
def test_database_without_store_reader(
    name: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    url = name if "://" in name else str(tmp_path / name)
    if "://" not in name:
        Path(url).write_bytes(b"")
    monkeypatch.setitem(sys.modules, "shared_autonomy.store", types.ModuleType("store"))
    with pytest.raises(ConfigError, match=r"needs `shared_autonomy.store.read_study_frames`"):
        load_study(url)


def test_missing_database_file_is_not_created(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="does not exist"):
        load_study(tmp_path / "study.sqlite")
    assert not (tmp_path / "study.sqlite").exists()


def test_database_through_store_reader(monkeypatch: pytest.MonkeyPatch) -> None:
    store = types.ModuleType("store")
    calls: list[str] = []

    def read_study_frames(url: str) -> dict[str, object]:
        calls.append(url)
        return {
            "episodes": pd.read_csv(STUDY / "episodes.csv"),
            "questionnaire": pd.read_csv(STUDY / "questionnaire.csv"),
            "study": {"experiments": ["EXP-1", "EXP-2", "EXP-3", "EXP-4", "EXP-5"]},
        }

    store.read_study_frames = read_study_frames  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "shared_autonomy.store", store)
    data = load_study("sqlite:///runs/study.sqlite")
    assert calls == ["sqlite:///runs/study.sqlite"]
    assert data.source == "sqlite:///runs/study.sqlite"
    assert len(data.episodes) == 500 and len(data.questionnaire) == 250 and data.steps is None


def test_a_bad_questionnaire_csv_is_named_in_the_error(tmp_path: Path) -> None:
    episodes = tmp_path / "episodes.csv"
    pd.DataFrame(
        {
            "participant": ["P1", "P1"],
            "experiment": ["EXP-1", "EXP-5"],
            "lh_step": [1, 1],
            "satisfaction": [0.5, 0.7],
            "override_rate": [0.1, 0.0],
            "task_return": [0.05, 0.09],
            "episode_length": [14, 12],
        }
    ).to_csv(episodes, index=False)
    answers = tmp_path / "answers.csv"
    answers.write_text("participant,experiment,item\nP1,EXP-1,1\n")
    with pytest.raises(ConfigError, match=r"questionnaire answers of .*answers\.csv lack"):
        load_study(episodes, questionnaire_csv=answers)


def _stats_text(data: StudyData) -> str:
    stats = compute_stats(dataclasses.replace(data, source="study"))
    return json.dumps(json_ready(stats_entries(stats)), sort_keys=True)


def test_an_export_with_today_s_headers_gives_the_stats_of_one_with_the_old_headers(
    tmp_path: Path,
) -> None:
    """tests/data/synthetic_study keeps the headers written before issue 16's vocabulary
    (``overrides``): read under today's names, it gives what the same folder with today's
    headers gives."""
    header = (STUDY / "episodes.csv").read_text().splitlines()[0].split(",")
    assert "overrides" in header and "override_rate" not in header
    new = tmp_path / "new_headers"
    shutil.copytree(STUDY, new)
    old_lines = (STUDY / "episodes.csv").read_text().split("\n", 1)
    renamed = [OLD_HEADERS["episodes"].get(name, name) for name in header]
    (new / "episodes.csv").write_text(",".join(renamed) + "\n" + old_lines[1])
    old_data, new_data = load_study(STUDY), load_study(new)
    assert "override_rate" in old_data.episodes.columns
    assert "overrides" not in old_data.episodes.columns
    pd.testing.assert_frame_equal(old_data.episodes, new_data.episodes)
    assert _stats_text(old_data) == _stats_text(new_data)
    assert '"override_rate"' in _stats_text(new_data)


def test_old_step_and_count_headers_are_read_under_today_s_names() -> None:
    episodes = pd.read_csv(STUDY / "episodes.csv").assign(positives=3, overrides_count=1)
    steps = pd.read_csv(STUDY / "steps.csv").assign(satisfaction=1)
    data = StudyData.from_frames(episodes, steps=steps)
    assert {"n_positive", "n_overrides", "override_rate"} <= set(data.episodes.columns)
    assert data.steps is not None and set(data.steps["rating"]) == {1}
    # A frame holding both names keeps today's column as it is.
    both = episodes.assign(override_rate=0.5)
    assert set(StudyData.from_frames(both).episodes["override_rate"]) == {0.5}


@pytest.mark.parametrize(
    ("description", "message"),
    [
        ('{"experiments": 5}', "'experiments' in the study description of .* is 5: give a list"),
        ('{"experiments": ["EXP-1", null]}', "experiment None in the study description"),
        ('{"settings": "fast"}', "'settings' in the study description of .* is 'fast'"),
        ('{"reference": 3}', "'reference' in the study description of .* is 3: give"),
        ("[1, 2]", "must be a JSON object"),
    ],
)
def test_a_malformed_study_json_names_the_field(
    description: str, message: str, tmp_path: Path
) -> None:
    shutil.copy(STUDY / "episodes.csv", tmp_path / "episodes.csv")
    (tmp_path / "study.json").write_text(description, encoding="utf-8")
    with pytest.raises(ConfigError, match=message):
        load_study(tmp_path)


@pytest.mark.parametrize("score", [99, 0, -1, 7.5])
def test_a_score_outside_the_likert_scale_is_refused(score: float, tmp_path: Path) -> None:
    answers = pd.read_csv(STUDY / "questionnaire.csv")
    answers["score"] = answers["score"].astype(float)
    answers.loc[3, "score"] = score
    answers.to_csv(tmp_path / "q.csv", index=False)
    with pytest.raises(ConfigError, match=f"score {score:g} in row 3 is outside the 1..7"):
        load_study(STUDY / "episodes.csv", tmp_path / "q.csv")


def test_the_analysis_scale_is_the_questionnaires() -> None:
    from shared_autonomy.analysis.reference import LIKERT_SCALE
    from shared_autonomy.study.questionnaire import SCALE

    assert LIKERT_SCALE == SCALE
