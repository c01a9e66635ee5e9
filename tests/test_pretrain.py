"""PPO pre-training: the operator model, the reward term R2, evaluation, the CLI."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from shared_autonomy.env import FellerBuncherEnv, WorldState, WorldTables, load_layout
from shared_autonomy.env.world import goal_membership
from shared_autonomy.errors import ConfigError
from shared_autonomy.planner import optimal_return
from shared_autonomy.policy import Policy, load_base_policy
from shared_autonomy.pretrain import (
    NoopOnInvalidAction,
    OperatorModelConfig,
    PretrainConfig,
    VectorOperatorModel,
    evaluate_greedy,
    optimal_agreement,
    pretrain,
)


def test_operator_model_points_toward_its_hidden_goal() -> None:
    tables = WorldTables.of(load_layout("paper"))
    n = 200
    state = WorldState.initial(tables, n)
    model = VectorOperatorModel(
        tables, n, OperatorModelConfig(plan_start_prob=1.0), np.random.default_rng(0)
    )
    actions, fresh = model.act(state, np.ones(n, dtype=bool))
    assert fresh.all()
    members = goal_membership(tables, state)
    assert members[np.arange(n), model.target].all()
    assert set(model.target.tolist()) == {0, 1, 2}  # uniform over the three trees
    # Every direct action shortens the distance to that copy's target.
    goal = tables.goal_cells[model.target]
    before = tables.goal_distance[state.cell, model.target]
    after = tables.goal_distance[tables.next_cell[state.cell, actions], model.target]
    assert np.all(after == before - 1) and np.all(goal >= 0)
    # Without a plan start and step_prob = 0 nobody acts.
    quiet = VectorOperatorModel(
        tables, n, OperatorModelConfig(step_prob=0.0), np.random.default_rng(0)
    )
    actions, fresh = quiet.act(state, np.zeros(n, dtype=bool))
    assert not fresh.any() and np.all(actions == -1)


def test_tiny_pretrain_is_deterministic() -> None:
    config = PretrainConfig(total_steps=4096, num_envs=16, rollout_steps=32, seed=3)
    first, second = pretrain(config), pretrain(config)
    assert first.env_steps == 4096 and len(first.history) == 8
    assert first.policy.weights_sha256() == second.policy.weights_sha256()
    assert first.optimal_return == pytest.approx(optimal_return("paper"))


def test_shipped_policies_meet_their_definitions() -> None:
    optimum = optimal_return("paper")
    solved = load_base_policy("paper", "solved")
    assert evaluate_greedy(solved, "paper", 100) >= 0.95 * optimum
    suboptimal = load_base_policy("paper")
    assert suboptimal.metadata["trainer"] == "shared_autonomy.suboptimal"
    assert optimal_agreement(suboptimal) < optimal_agreement(solved)


def test_untrained_policy_is_not_solved() -> None:
    policy = Policy(47, seed=0)
    assert evaluate_greedy(policy, "paper", 100) < 0.95 * optimal_return("paper")


def test_config_errors_name_the_field() -> None:
    with pytest.raises(ConfigError, match="degrade"):
        PretrainConfig(degrade=0.99)
    with pytest.raises(ConfigError, match="plan_start_prob"):
        OperatorModelConfig(plan_start_prob=1.5)
    # A minibatch of one sample has no spread to normalise its advantages by: the policy
    # became NaN and the greedy evaluation then walked off the band.
    with pytest.raises(ConfigError, match=r"batch num_envs × rollout_steps = 4 .* 2 × minibat"):
        PretrainConfig(num_envs=1, rollout_steps=4, minibatches=4)


def test_a_layout_whose_optimum_is_not_positive_is_refused(tmp_path: Path) -> None:
    """Progress is a share of the planner's optimal return: 0 divided by zero, and a
    negative optimum read a worse policy as 189 % of it."""
    layout = tmp_path / "costly.toml"
    layout.write_text(
        'name = "costly"\n[grid]\nrings = 4\nsectors = [-3, 6]\n'
        "[task]\nstart = [0, 0]\nobjects = [[1, 1], [1, 0], [1, 4]]\nstorage = [0, -2]\n"
        "[reward]\ngrab_bonus = 0.0\nunload_bonus = 0.0\n",
        encoding="utf-8",
    )
    with pytest.raises(ConfigError, match=r"optimal return is -0\.\d+, .* needs it positive"):
        pretrain(PretrainConfig(layout=str(layout), total_steps=64, num_envs=4, rollout_steps=16))


def test_noop_wrapper_keeps_the_state_and_counts_the_step() -> None:
    env = NoopOnInvalidAction(FellerBuncherEnv(max_steps=2))
    env.reset(seed=0)
    _, reward, terminated, truncated, info = env.step(3)
    assert (reward, terminated, truncated, info["cell"]) == (-0.03, False, False, (0, 0))
    _, _, _, truncated, info = env.step(3)
    assert truncated and info["step"] == 2


def test_a_noop_repeats_no_event_of_the_step_before() -> None:
    """An invalid action after an unloading step reported that unload (and its option and
    duration) again: anything summing info["unloaded"] counted it twice."""
    env = NoopOnInvalidAction(FellerBuncherEnv())
    env.reset(seed=0)
    for action in (2, 3, 1, 1):  # out to the tree at [1, 0], back, round to storage [0, -2]
        *_, info = env.step(action)
    assert info["unloaded"] == 1 and info["cell"] == (0, -2)
    *_, info = env.step(3)  # B at ring 0: impermissible
    assert info["invalid_action"] and info["cell"] == (0, -2) and info["stored"] == 1
    assert (info["unloaded"], info["grabbed"], info["option"], info["duration"]) == (
        0, False, "", 0.0,
    )  # fmt: skip


def test_cli_smoke_run_writes_a_loadable_checkpoint(tmp_path) -> None:
    out = tmp_path / "pi0.pt"
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "shared_autonomy",
            "pretrain",
            "--steps",
            "2048",
            "--num-envs",
            "16",
            "--seed",
            "1",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    assert f"wrote {out}" in done.stdout
    policy = Policy.load(out)
    assert policy.metadata["env_steps"] == 2048 and policy.metadata["config"]["seed"] == 1
    bad = subprocess.run(
        [sys.executable, "-m", "shared_autonomy", "pretrain", "--degrade", "2", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert bad.returncode == 2 and "degrade" in bad.stderr


def test_an_interrupted_pretrain_says_that_nothing_was_written(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """Ctrl-C in training said only "interrupted": the user could not tell whether a
    checkpoint was kept, or whether a rerun resumes."""
    import shared_autonomy.pretrain as pretrain_module
    from shared_autonomy.cli import main

    real = pretrain_module.pretrain

    def ctrl_c_after_the_first_batch(config: Any, progress: Any = None) -> Any:
        def interrupt(steps: int, evaluation: Any) -> None:
            raise KeyboardInterrupt

        return real(config, interrupt)

    monkeypatch.setattr(pretrain_module, "pretrain", ctrl_c_after_the_first_batch)
    out = tmp_path / "pi0.pt"
    args = ["pretrain", "--steps", "2048", "--num-envs", "16", "--rollout-steps", "16"]
    assert main([*args, "--out", str(out)]) == 130
    assert not out.exists()
    err = capsys.readouterr().err
    assert f"'{out}' not written. A pre-training run does not resume: rerun" in err
