"""Arbitration through the per-step decision: the paper's experiments unchanged, variants by
name."""

from __future__ import annotations

from pathlib import Path

import pytest

from shared_autonomy.analysis import load_study
from shared_autonomy.arbitration import Adapting, NoArbitration
from shared_autonomy.channels import get_experiment
from shared_autonomy.env import FellerBuncherEnv
from shared_autonomy.errors import ConfigError
from shared_autonomy.operators import OperatorParams, SimulatedOperator
from shared_autonomy.policy import load_base_policy
from shared_autonomy.session import Session
from shared_autonomy.study import StudyConfig, run_study
from shared_autonomy.study.config import load_study_config
from shared_autonomy.transitions import Source


def _episode(experiment: str, arbitration: object | None = None) -> list[tuple[object, ...]]:
    policy = load_base_policy("paper")
    env = FellerBuncherEnv(encoder=policy.encoder_name)
    operator = SimulatedOperator(OperatorParams(), seed=3)
    session = Session(env, policy, operator, get_experiment(experiment), arbitration=arbitration)  # type: ignore[arg-type]
    result = session.run_episode(seed=11)
    return [(t.action, t.source, round(t.behaviour_prob, 12), t.goal) for t in result.transitions]


def test_the_paper_experiments_are_their_default_arbitrations() -> None:
    assert get_experiment("EXP-5").method == "adapting"
    assert get_experiment("EXP-4").method == "none"
    assert _episode("EXP-5") == _episode("EXP-5", Adapting()) == _episode("EXP-5:adapting")
    assert _episode("EXP-4") == _episode("EXP-4", NoArbitration()) == _episode("EXP-4:none")


def test_a_baseline_proposes_with_positive_probabilities_and_is_recorded_as_assisted() -> None:
    steps = _episode("EXP-5:hindsight")
    sources = {source for _, source, _, _ in steps}
    assert Source.ASSISTED in sources and Source.SHFT not in sources
    assert all(0.0 < mu <= 1.0 for _, _, mu, _ in steps)


def test_unknown_arbitrations_and_settings_are_refused_by_name(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="arbitration 'sharing' is unknown"):
        get_experiment("EXP-5:sharing")
    study = tmp_path / "study.toml"
    study.write_text(
        '[study]\nexperiments = ["EXP-5", "EXP-5:blend"]\n[arbitration.blend]\nalpha = 1\n'
    )
    with pytest.raises(ConfigError, match="unknown setting 'alpha'"):
        load_study_config(study)
    study.write_text(
        '[study]\nexperiments = ["EXP-5", "5:blend"]\n[arbitration.blend]\nconfidence_low = 0.3\n'
    )
    config = load_study_config(study)
    assert config.experiments == ("EXP-5", "EXP-5:blend")
    assert config.arbitration == {"blend": {"confidence_low": 0.3}}


def test_a_study_compares_arbitrations_against_the_paper_method(tmp_path: Path) -> None:
    db = tmp_path / "study.sqlite"
    config = StudyConfig(experiments=("EXP-5", "EXP-5:copilot"), participants=2, episodes=2, seed=4)
    run_study(config, db)
    data = load_study(str(db))
    assert data.experiments == ("EXP-5", "EXP-5:copilot") and data.reference == "EXP-5"
    assert set(data.episodes["experiment"]) == {"EXP-5", "EXP-5:copilot"}
