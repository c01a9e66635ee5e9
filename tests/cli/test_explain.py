"""``shared-autonomy explain``: Figure 9 for any state, as text, JSON and a bar chart."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from shared_autonomy.cli import main
from shared_autonomy.env import WorldState, WorldTables, get_encoder, load_layout

PAPER_ARGS = ["--state", "0,0", "--human-action", "L", "--prior", "0.142,0.673,0.087,0.098"]


def explain(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "shared_autonomy", "explain", *args],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )


def test_json_of_the_paper_example_parsed_in_a_subprocess() -> None:
    result = explain(*PAPER_ARGS, "--json")
    assert result.returncode == 0, result.stderr
    record = json.loads(result.stdout.strip().splitlines()[-1])
    assert list(record) == ["goal", "goal_probs", "likelihoods", "prior", "posterior", "action"]
    assert record["goal"] == [1, 1]
    assert record["action"] == 0
    assert [round(p, 3) for p in record["likelihoods"]] == [0.495, 0.009, 0.495, 0.0]
    np.testing.assert_allclose(record["posterior"], [0.589, 0.051, 0.36, 0.0], atol=0.002)
    assert record["prior"] == [0.142, 0.673, 0.087, 0.098]
    assert len(record["goal_probs"]) == 3
    assert record["goal_probs"][0] == max(record["goal_probs"])


def test_plot_writes_a_non_empty_png(tmp_path: Path) -> None:
    figure = tmp_path / "fig9.png"
    result = explain(*PAPER_ARGS, "--json", "--plot", str(figure))
    assert result.returncode == 0, result.stderr
    json.loads(result.stdout)  # stdout stays one JSON object; the note goes to stderr
    data = figure.read_bytes()
    assert data.startswith(b"\x89PNG\r\n\x1a\n")
    assert len(data) > 5_000


def test_text_table_shows_every_row(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["explain", *PAPER_ARGS]) == 0
    out = capsys.readouterr().out
    assert "[1, 1]                 0.879  ← g*" in out
    assert "likelihood          0.495    0.009    0.495    0.000" in out
    assert "posterior π_sh      0.588    0.051    0.361    0.000" in out
    assert "prior π0            0.142    0.673    0.087    0.098" in out
    assert "impermissible here (leave the band): B" in out
    assert "aligned action: L (0) (π0 alone: R (1))" in out


def test_pi0_alone_is_a_permissible_action(capsys: pytest.CaptureFixture[str]) -> None:
    """The prior's mass on B (outside the band at [0, 0]) is not π0's proposal there."""
    args = ["--state", "0,0", "--human-action", "L", "--prior", "0.1,0.2,0.1,0.6"]
    assert main(["explain", *args]) == 0
    assert "(π0 alone: R (1))" in capsys.readouterr().out


def test_options_goals_beta_carried_and_codes(capsys: pytest.CaptureFixture[str]) -> None:
    args = ["--state", "1,0", "--human-action", "2", "--goals", "3,2;1,-2"]
    assert main(["explain", *args, "--prior", "0.25,0.25,0.25,0.25", "--json"]) == 0
    record = json.loads(capsys.readouterr().out)
    assert record["goal"] == [3, 2]  # F to [2, 0]: 3 from [3, 2], 3 from [1, -2]: the first
    q = np.exp(-4.0)
    np.testing.assert_allclose(record["likelihoods"], np.array([1, q, 1, q]) / (2 + 2 * q))
    assert main(["explain", *args, "--prior", "0.25,0.25,0.25,0.25", "--json", "--beta", "0"]) == 0
    assert json.loads(capsys.readouterr().out)["posterior"] == [0.25] * 4
    carried = ["--state=0,-1", "--human-action", "R", "--carried", "1", "--json"]
    assert main(["explain", *carried, "--prior", "0.4,0.3,0.2,0.1"]) == 0
    record = json.loads(capsys.readouterr().out)
    assert record["goal"] == [0, -2] and record["goal_probs"] == [1.0]  # storage only
    assert record["action"] == 1


def test_policy_checkpoint_gives_the_prior_the_session_aligns(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The prior is π0 at the state with the human's action in it, as the session's decision
    reads it at a plan start (the prompt's ``prior``), not π0 without it."""
    from shared_autonomy.channels import EXPERIMENTS, Moment, Signals
    from shared_autonomy.env import FellerBuncherEnv
    from shared_autonomy.operators.scripted import ScriptedOperator
    from shared_autonomy.policy import load_base_policy
    from shared_autonomy.session import Session

    tables = WorldTables.of(load_layout("paper"))
    policy = load_base_policy("paper", variant="solved")  # trained with people's inputs
    encoder = get_encoder(str(policy.encoder_name))
    path = tmp_path / "pi0.pt"
    policy.save(path)
    operator = ScriptedOperator([Signals(direct_action=0)], moments=[Moment.PLAN_START])
    session = Session(FellerBuncherEnv(), policy, operator, EXPERIMENTS["EXP-5"])
    session.reset(seed=0)
    assert session.env.cell == (0, 0)
    session.step()
    shown = operator.prompts[1]
    assert shown.moment is Moment.PROPOSAL
    state = WorldState.initial(tables, n=1, start=np.array([tables.layout.cell_index((0, 0))]))
    without = policy.probabilities(encoder.encode(tables, state), tables.masks[state.cell])[0]
    assert np.abs(np.asarray(shown.prior) - without).max() > 0.1  # the human action counts
    command = ["explain", "--state", "0,0", "--human-action", "L", "--policy", str(path), "--json"]
    assert main(command) == 0
    record = json.loads(capsys.readouterr().out)
    np.testing.assert_allclose(record["prior"], shown.prior, rtol=1e-12)
    np.testing.assert_allclose(record["posterior"], shown.probs, rtol=1e-12)
    code = main([*command, "--layout", "lab"])
    assert code == 2
    assert "--policy" in capsys.readouterr().err


BAD_INPUTS = [
    (
        ["--state", "0,0", "--human-action", "L", "--prior", "0,0,0,1"],
        "--prior '0,0,0,1' puts no probability on an action permissible at [0, 0]",
    ),
    (
        ["--state", "0,0", "--human-action", "L", "--prior", "0.25,0.25,0.25,0.25", "--goals", ""],
        "--goals '' is empty",
    ),
    (
        ["--state", "4,0", "--human-action", "L", "--prior", "0.25,0.25,0.25,0.25"],
        "--state [4, 0] is outside the band",
    ),
    (
        ["--state", "0,7", "--human-action", "L", "--prior", "0.25,0.25,0.25,0.25"],
        "--state [0, 7] is outside",
    ),
    (
        ["--state", "zero", "--human-action", "L", "--prior", "0.25,0.25,0.25,0.25"],
        "--state 'zero' must be a cell",
    ),
    (
        ["--state", "0,0", "--human-action", "B", "--prior", "0.25,0.25,0.25,0.25"],
        "--human-action B is impermissible",
    ),
    (
        ["--state", "0,0", "--human-action", "X", "--prior", "0.25,0.25,0.25,0.25"],
        "--human-action 'X' is not one of",
    ),
    (
        ["--state", "0,0", "--human-action", "7", "--prior", "0.25,0.25,0.25,0.25"],
        "--human-action '7'",
    ),
    (
        ["--state", "0,0", "--human-action", "L", "--prior", "0.5,0.5,0"],
        "--prior '0.5,0.5,0' has 3 values",
    ),
    (["--state", "0,0", "--human-action", "L", "--prior", "0.2,0.2,0.2,0.2,0.2"], "has 5 values"),
    (
        ["--state", "0,0", "--human-action", "L", "--prior", "0.6,0.6,-0.2,0"],
        "--prior '0.6,0.6,-0.2,0' has a negative",
    ),
    (
        ["--state", "0,0", "--human-action", "L", "--prior", "0.5,0.4,0,0"],
        "--prior '0.5,0.4,0,0' sums to 0.9",
    ),
    (["--state", "0,0", "--human-action", "L", "--prior", "0.25,0.25,0.25,0.250002"], "sums to 1"),
    (
        ["--state", "0,0", "--human-action", "L", "--prior", "a,b,c,d"],
        "--prior 'a,b,c,d' must be four numbers",
    ),
    (
        ["--state", "0,0", "--human-action", "L", "--prior", "nan,0,0,1"],
        "--prior 'nan,0,0,1' must hold finite",
    ),
    (["--state", "0,0", "--human-action", "L"], "a prior is needed: give π0(a | s) with --prior"),
    ([*PAPER_ARGS, "--goals", "1,1;1,12"], "--goals [1, 12] is outside"),
    ([*PAPER_ARGS, "--goals", "1,1;1,1"], "--goals '1,1;1,1' lists a cell twice"),
    ([*PAPER_ARGS, "--goals", ";"], "--goals ';' lists no cell"),
    ([*PAPER_ARGS, "--beta", "0.5"], "--beta 0.5"),
    ([*PAPER_ARGS, "--carried", "2"], "--carried 2 must be in 0..1"),
    ([*PAPER_ARGS, "--carried", "-1"], "--carried -1"),
    ([*PAPER_ARGS, "--layout", "nowhere"], "--layout: layout 'nowhere' is neither"),
    ([*PAPER_ARGS, "--plot", "/no/such/dir/fig.png"], "--plot '/no/such/dir/fig.png': directory"),
    ([*PAPER_ARGS, "--plot", "fig.gif"], "--plot 'fig.gif' must end in .png"),
    (
        ["--state", "0,0", "--human-action", "L", "--policy", "/no/such/pi0.pt"],
        "--policy '/no/such/pi0.pt'",
    ),
]


@pytest.mark.parametrize(("args", "message"), BAD_INPUTS, ids=[m for _, m in BAD_INPUTS])
def test_bad_input_exits_2_naming_the_argument(
    args: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["explain", *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith("shared-autonomy explain: error: ")
    assert message in err


@pytest.mark.parametrize(
    ("args", "flag"),
    [
        ([*PAPER_ARGS, "--policy", "x.pt"], "argument --policy: not allowed with argument --prior"),
        ([*PAPER_ARGS, "--beta", "minus"], "argument --beta: invalid float value"),
        ([*PAPER_ARGS, "--mode", "mean"], "argument --mode: invalid choice"),
        (
            ["--human-action", "L", "--prior", "1,0,0,0"],
            "the following arguments are required: --state",
        ),
    ],
)
def test_argparse_errors_exit_2_naming_the_argument(
    args: list[str], flag: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main(["explain", *args])
    assert exit_info.value.code == 2
    assert flag in capsys.readouterr().err


def test_bad_input_exit_code_from_the_installed_command() -> None:
    result = explain("--state", "0,0", "--human-action", "B", "--prior", "0.25,0.25,0.25,0.25")
    assert result.returncode == 2
    assert "--human-action B is impermissible at --state [0, 0]" in result.stderr
    assert result.stdout == ""


def test_a_policy_of_ones_own_layout_file_asks_for_that_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from shared_autonomy.policy import Policy

    path = tmp_path / "site.pt"
    Policy(47, seed=0, layout_name="site").save(path)
    code = main(["explain", "--state", "0,0", "--human-action", "L", "--policy", str(path)])
    assert code == 2
    err = capsys.readouterr().err
    assert "trained on layout 'site', which is not a shipped layout" in err
    assert "--layout site.toml" in err
