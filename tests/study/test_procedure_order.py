"""Counterbalancing (``[procedure] order = "latin"``): Williams' balanced Latin square, the
runs created in each participant's order, a simulated person's results independent of it,
and the order-effect test of the analysis."""

from __future__ import annotations

import itertools
from collections import Counter
from dataclasses import replace
from pathlib import Path

import pytest

from shared_autonomy.analysis import analyze, load_study
from shared_autonomy.env import WorldTables, get_encoder, load_layout
from shared_autonomy.errors import ConfigError
from shared_autonomy.policy import Policy
from shared_autonomy.store import read_study_frames
from shared_autonomy.study.config import StudyConfig, load_study_config
from shared_autonomy.study.procedure import (
    ProcedureConfig,
    balanced_latin_square,
    experiment_order,
)
from shared_autonomy.study.runner import prepare_human, prepare_study, run_study

FOUR = ("EXP-1", "EXP-2", "EXP-3", "EXP-5")


@pytest.mark.parametrize("n", range(1, 8))
def test_the_square_balances_positions_and_first_order_carry_over(n: int) -> None:
    rows = balanced_latin_square(n)
    assert len(rows) == (n if n % 2 == 0 else 2 * n)
    assert all(sorted(row) == list(range(n)) for row in rows)
    for position in range(n):  # every condition equally often at every position
        counts = Counter(row[position] for row in rows)
        assert len(set(counts.values())) == 1 and len(counts) == n
    pairs = Counter(p for row in rows for p in itertools.pairwise(row))
    if n > 1:  # every condition right after every other equally often
        assert len(pairs) == n * (n - 1) and len(set(pairs.values())) == 1


def test_fixed_is_the_paper_order_and_a_bad_order_names_the_field(tmp_path: Path) -> None:
    assert experiment_order(FOUR, 3, "fixed") == FOUR
    assert experiment_order(FOUR, 4, "latin") == experiment_order(FOUR, 0, "latin")
    path = tmp_path / "study.toml"
    path.write_text('[procedure]\norder = "zigzag"\n', encoding="utf-8")
    with pytest.raises(ConfigError, match=r"\[procedure\] field 'order' = 'zigzag' must be"):
        load_study_config(path)
    path.write_text('[procedure]\norder = "latin"\n', encoding="utf-8")
    assert load_study_config(path).procedure.order == "latin"


@pytest.fixture(scope="module")
def policy_path(tmp_path_factory: pytest.TempPathFactory) -> str:
    tables = WorldTables.of(load_layout("paper"))
    policy = Policy(get_encoder("paper").size(tables), seed=7)
    return str(policy.save(tmp_path_factory.mktemp("policy") / "pi0.pt"))


def small(policy_path: str, order: str) -> StudyConfig:
    return StudyConfig(
        name="order", policy=policy_path, experiments=FOUR, participants=4, episodes=2,
        procedure=ProcedureConfig(order=order),
    )  # fmt: skip


def test_runs_follow_each_participants_row_and_results_do_not_depend_on_it(
    policy_path: str, tmp_path: Path
) -> None:
    latin, fixed = tmp_path / "latin.sqlite", tmp_path / "fixed.sqlite"
    run_study(small(policy_path, "latin"), latin)
    run_study(small(policy_path, "fixed"), fixed)
    runs = read_study_frames(str(latin))["runs"].sort_values(["participant", "position"])
    for index, (_, rows) in enumerate(runs.groupby("participant", sort=True)):
        assert tuple(rows.experiment) == experiment_order(FOUR, index, "latin")
    keep = ["participant", "experiment", "lh_step", "satisfaction", "override_rate",
            "task_return", "episode_length"]  # fmt: skip
    a = read_study_frames(str(latin))["episodes"][keep].sort_values(keep[:3])
    b = read_study_frames(str(fixed))["episodes"][keep].sort_values(keep[:3])
    assert a.reset_index(drop=True).equals(b.reset_index(drop=True))

    analysis = analyze(load_study(str(latin)), tmp_path / "report", lh_steps=(1,))
    effects = analysis.stats.order_effects[1]
    assert set(effects) >= {"satisfaction", "override_rate", "task_return", "episode_length"}
    assert effects["satisfaction"].n == 4 and effects["satisfaction"].df1 == 3
    assert "Order effects" in (tmp_path / "report" / "tables.md").read_text()
    plain = analyze(load_study(str(fixed)), tmp_path / "plain", lh_steps=(1,))
    assert plain.stats.order_effects == {}


def test_people_are_ordered_by_enrolment_and_keep_their_order_on_resume(
    policy_path: str, tmp_path: Path
) -> None:
    db = tmp_path / "people.sqlite"
    config = replace(small(policy_path, "latin"), participants=1)
    orders = {}
    for name in ("H01", "H02", "H03"):
        store, _, specs = prepare_human(config, db, name)
        store.close()
        orders[name] = tuple(s.experiment for s in specs)
        assert [s.experiment_index for s in specs] == [FOUR.index(e) for e in orders[name]]
    assert [orders[n] for n in ("H01", "H02", "H03")] == [
        experiment_order(FOUR, k, "latin") for k in range(3)
    ]
    store, _, again = prepare_human(config, db, "H02")
    store.close()
    assert tuple(s.experiment for s in again) == orders["H02"]
    store, _, simulated = prepare_study(config, tmp_path / "sim.sqlite")
    store.close()
    assert tuple(s.experiment for s in simulated) == experiment_order(FOUR, 0, "latin")
