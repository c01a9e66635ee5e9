"""The search on target figures: deterministic evaluations, and it finds a known population."""

from __future__ import annotations

import tomllib
from dataclasses import replace
from pathlib import Path

import pytest

from shared_autonomy.calibration import SearchConfig, Target, calibrate_to_targets
from shared_autonomy.calibration.targets import simulate_seed
from shared_autonomy.cli import main
from shared_autonomy.study import load_study_config

BUDGET = 7


def tiny(value: float) -> SearchConfig:
    """A search of ``leniency`` on EXP-1's satisfaction with 2 people, one seed and a few
    evaluations (leniency is continuous in 2 people; a share of route styles is not)."""
    target = Target("EXP-1", "satisfaction", value)
    return SearchConfig(
        targets=(target,),
        participants=2,
        seeds=(0,),
        max_evaluations=BUDGET,
        fit=(("satisfaction", "leniency"),),
    )


def test_the_search_recovers_the_leniency_behind_a_satisfaction() -> None:
    probe = tiny(0.5)
    truth = probe.population([0.75])
    produced = simulate_seed(probe, truth, 0)[0]
    assert simulate_seed(probe, truth, 0)[0] == produced  # common random numbers
    settings = tiny(produced)
    seen: list[float] = []
    result = calibrate_to_targets(settings, lambda e: seen.append(e.objective))
    assert len(seen) == len(result.evaluations) <= BUDGET
    distinct = {e.population for e in result.evaluations}
    assert len(distinct) == len(result.evaluations)  # a point come back to is not re-simulated
    start = result.evaluations[0]
    assert start.population.leniency == settings.base.population.leniency
    assert result.best.objective < start.objective
    low, high = result.population.leniency
    assert (low + high) / 2 == pytest.approx(0.75, abs=0.2)
    base_low, base_high = settings.base.population.leniency
    assert high - low == pytest.approx(base_high - base_low)  # the half-width is kept
    assert result.population.override_propensity == settings.base.population.override_propensity
    assert abs(result.residuals[0]) < 0.02


def test_seeds_simulated_at_once_give_the_serial_search() -> None:
    # Two seeds on two worker processes: the same evaluations, in the same order.
    settings = replace(tiny(0.5), seeds=(0, 1), max_evaluations=3)
    serial = calibrate_to_targets(settings)
    parallel = calibrate_to_targets(replace(settings, workers=2))
    assert parallel.evaluations == serial.evaluations
    assert parallel.message == serial.message


def test_the_command_writes_a_loadable_section_with_its_provenance(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "population.toml"
    argv = ["calibrate", "--out", str(out), "--participants", "2", "--seeds", "0"]
    assert main([*argv, "--maxfev", "2", "--quiet"]) == 0
    printed = capsys.readouterr().out
    text = out.read_text(encoding="utf-8")
    header = [line for line in text.splitlines() if line.startswith("#")]
    command = (
        f"shared-autonomy calibrate --out {out} --target EXP-1:satisfaction=0.423 --target "
        "EXP-1:override_rate=0.073 --lh-step 1 --participants 2 --seeds 0 --maxfev 2"
    )
    assert f"# command: {command}" in header
    assert any("EXP-1 satisfaction: target 0.423, simulated" in line for line in header)
    assert any("EXP-1 override_rate: target 0.073, simulated" in line for line in header)
    assert "#     arc_first_share: float = " in text and "override_propensity: Range = (" in text
    assert "(satisfaction -> arc_first_share, override_rate -> override_propensity)" in text
    # The budget is of distinct simulations, and a spent one is said so (not as scipy's
    # "maximum number of function evaluations", which also counts points it came back to).
    assert "2 evaluations of at most 2 (the budget of 2 distinct evaluations is spent)" in text
    population = load_study_config(out).population
    written = tomllib.loads(text)["population"]
    assert written["arc_first_share"] == population.arc_first_share
    assert written["override_propensity"] == list(population.override_propensity)
    assert "residual" in printed and f"(remake it: {command})" in printed


def test_a_chosen_lever_is_spelled_out_in_the_command(tmp_path: Path) -> None:
    out = tmp_path / "population.toml"
    argv = ["calibrate", "--out", str(out), "--participants", "2", "--seeds", "0", "--maxfev"]
    assert main([*argv, "1", "--fit", "satisfaction=leniency", "--quiet"]) == 0
    text = out.read_text(encoding="utf-8")
    assert "EXP-1:override_rate=0.073 --fit satisfaction=leniency --lh-step 1" in text
    assert "#     leniency: Range = (" in text and "arc_first_share: float" not in text
