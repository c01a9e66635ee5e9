"""``shared-autonomy explain``: the short-horizon fine-tuning of one state, as in Figure 9.

Given a cell, the human's direct action and the base policy's prior π0 (typed in, or read
from a policy checkpoint), it prints the inferred goal ``g*`` (Eq. 2), the goal
probabilities, the likelihoods (Eq. 3), the prior, the posterior (Eq. 1) and the aligned
action; ``--json`` prints them as one object, ``--plot`` draws the paper's Figure 9 bars.

    shared-autonomy explain --state 0,0 --human-action L --prior 0.142,0.673,0.087,0.098
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from shared_autonomy.env import Action, Layout, WorldState, WorldTables, get_encoder, load_layout
from shared_autonomy.env.layout import Cell
from shared_autonomy.env.world import goal_space
from shared_autonomy.errors import ConfigError, SharedAutonomyError
from shared_autonomy.inference import PAPER_BETA, Explanation, InferenceConfig, explain_step

#: Keys of the ``--json`` object, in order.
JSON_KEYS = ("goal", "goal_probs", "likelihoods", "prior", "posterior", "action")
PRIOR_TOLERANCE = 1e-6

EXAMPLES = """\
examples:
  the paper's §7.1 situation (Figure 9):
    shared-autonomy explain --state 0,0 --human-action L --prior 0.142,0.673,0.087,0.098
  your own goal space, as JSON, with the bar chart:
    shared-autonomy explain --state 1,2 --human-action F --goals "3,2;0,-2" \\
        --prior 0.25,0.25,0.25,0.25 --json --plot fig9.png
  carrying a tree (the goal space is then the storage cell):
    shared-autonomy explain --state 1,0 --human-action R --carried 1 --prior 0.4,0.3,0.2,0.1
"""


def add_parser(commands: Any) -> None:
    # Longer than ~60 lines: one declaration per flag, read top to bottom like --help.
    parser = commands.add_parser(
        "explain",
        help="show the short-horizon fine-tuning (goal inference and posterior) of one state",
        description=(
            "Bayesian goal inference and the aligned posterior at one state (paper §3.1, "
            "Eq. 1-3, Figure 9): from the human's direct action infer the goal g* among the "
            "goal space, weigh each permissible action by how it approaches g*, and align "
            "the base policy's prior to it."
        ),
        epilog=EXAMPLES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--state", required=True, metavar="R,THETA", help="the cell s, e.g. 0,0")
    parser.add_argument(
        "--human-action",
        required=True,
        metavar="A",
        help="the human's direct action aH: L R F B or 0..3 (L = θ+1, R = θ−1, F = r+1, B = r−1)",
    )
    source = parser.add_mutually_exclusive_group()
    source.add_argument(
        "--prior",
        metavar="P_L,P_R,P_F,P_B",
        help="π0(a | s): four probabilities summing to 1 (a leading minus needs --prior=…)",
    )
    source.add_argument(
        "--policy", metavar="CHECKPOINT", help="read π0(a | s) from a policy checkpoint"
    )
    parser.add_argument(
        "--goals",
        metavar='"R,THETA;…"',
        help="the goal space G (default: the layout's at that state)",
    )
    parser.add_argument(
        "--layout",
        metavar="NAME|FILE",
        help="shipped layout name, or a TOML or YAML file (default: paper, or the checkpoint's)",
    )
    parser.add_argument(
        "--carried",
        type=int,
        default=0,
        metavar="N",
        help="objects in the end-effector, for the default goal space (default 0; at the "
        "layout's capacity the goal space is the storage cell)",
    )
    parser.add_argument(
        "--beta",
        type=float,
        default=PAPER_BETA,
        help=f"Boltzmann noise factor β <= 0 (default {PAPER_BETA}, the paper's)",
    )
    parser.add_argument(
        "--mode",
        choices=("argmax", "marginal"),
        default="argmax",
        help="argmax: the paper's evidence g*; marginal: Σ_g p(g | aH, s) p(g | a, s)",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object instead")
    parser.add_argument("--plot", metavar="FILE.png", help="write the Figure 9 bar chart")
    parser.set_defaults(run=run)


# --------------------------------------------------------------------------- parsing


def _ints(text: str, flag: str) -> Cell:
    parts = [p.strip() for p in text.replace("[", "").replace("]", "").split(",")]
    try:
        if len(parts) != 2:
            raise ValueError
        return (int(parts[0]), int(parts[1]))
    except ValueError:
        raise ConfigError(f"{flag} {text!r} must be a cell r,θ of two integers, e.g. 0,0") from None


def _cell(text: str, flag: str, layout: Layout) -> Cell:
    cell = _ints(text, flag)
    if not layout.contains(cell):
        raise ConfigError(
            f"{flag} {list(cell)} is outside the band of layout {layout.name!r}: r must be in "
            f"0..{layout.rings - 1} and θ in {layout.sectors[0]}..{layout.sectors[1]}"
        )
    return cell


def _goals(text: str, layout: Layout) -> list[Cell]:
    items = [item for item in text.split(";") if item.strip()]
    if not items:
        raise ConfigError(f'--goals {text!r} lists no cell: give cells as "r,θ;r,θ"')
    goals = [_cell(item, "--goals", layout) for item in items]
    if len(set(goals)) != len(goals):
        raise ConfigError(f"--goals {text!r} lists a cell twice: give each goal once")
    return goals


def _action(text: str, cell: Cell, layout: Layout) -> Action:
    try:
        action = Action.parse(text)
    except SharedAutonomyError:
        raise ConfigError(
            f"--human-action {text!r} is not one of L, R, F, B or a code 0..3"
        ) from None
    dr, dt = action.delta
    if not layout.contains((cell[0] + dr, cell[1] + dt)):
        allowed = [
            a.name for a in Action if layout.contains((cell[0] + a.delta[0], cell[1] + a.delta[1]))
        ]
        raise ConfigError(
            f"--human-action {action.name} is impermissible at --state {list(cell)}: it leaves "
            f"the band of layout {layout.name!r}; permissible there: {', '.join(allowed)}"
        )
    return action


def _prior(text: str) -> list[float]:
    try:
        values = [float(p) for p in text.split(",")]
    except ValueError:
        raise ConfigError(
            f"--prior {text!r} must be four numbers p_L,p_R,p_F,p_B, e.g. 0.25,0.25,0.25,0.25"
        ) from None
    if len(values) != len(Action):
        raise ConfigError(
            f"--prior {text!r} has {len(values)} values; expected {len(Action)}: p_L,p_R,p_F,p_B"
        )
    if not all(math.isfinite(v) for v in values):
        raise ConfigError(f"--prior {text!r} must hold finite numbers")
    if any(v < 0 for v in values):
        raise ConfigError(f"--prior {text!r} has a negative probability: all must be >= 0")
    total = math.fsum(values)
    if abs(total - 1.0) > PRIOR_TOLERANCE:
        raise ConfigError(
            f"--prior {text!r} sums to {total:.6g}; probabilities must sum to 1 "
            f"(± {PRIOR_TOLERANCE:g})"
        )
    return values


def _world(layout: Layout, cell: Cell, carried: int) -> tuple[WorldTables, WorldState]:
    tables = WorldTables.of(layout)
    if not 0 <= carried <= min(layout.capacity, len(layout.objects)):
        raise ConfigError(
            f"--carried {carried} must be in 0..{min(layout.capacity, len(layout.objects))} "
            f"(layout {layout.name!r} carries at most {layout.capacity})"
        )
    state = WorldState.initial(tables, n=1, start=np.array([layout.cell_index(cell)]))
    state.carried[0] = carried
    return tables, state


def _load_policy(path: str) -> Any:
    try:
        module = importlib.import_module("shared_autonomy.policy")
    except ImportError:
        module = None
    policy_class = getattr(module, "Policy", None)
    if policy_class is None:
        raise ConfigError(
            "--policy: policies are not available in this installation "
            "(no shared_autonomy.policy.Policy); give the prior with --prior p_L,p_R,p_F,p_B"
        )
    try:
        return policy_class.load(path)
    except SharedAutonomyError as error:
        raise ConfigError(f"--policy {path!r}: {error}") from None


def _policy_prior(
    policy: Any, path: str, tables: WorldTables, state: WorldState, human_action: int
) -> list[float]:
    """π0(a | s) of a checkpoint at ``state`` with the human's action ``aH`` in it, encoded as
    it was trained: the prior a session's decision reads at a plan start (paper §5.2.1, the
    state includes ``aH``; :meth:`Session.decide` sets it before encoding)."""
    layout = tables.layout
    if str(policy.layout_name) != layout.name:
        raise ConfigError(
            f"--policy {path!r} was trained on layout {policy.layout_name!r}, but --layout is "
            f"{layout.name!r}: pass --layout {policy.layout_name} or another checkpoint"
        )
    encoder = get_encoder(str(policy.encoder_name))
    state = state.copy()
    state.human_action[0] = human_action
    obs = encoder.encode(tables, state)
    try:
        probs = policy.probabilities(obs, tables.masks[state.cell])
    except SharedAutonomyError as error:
        raise ConfigError(f"--policy {path!r}: {error}") from None
    return [float(p) for p in np.asarray(probs, dtype=np.float64).reshape(-1)]


# --------------------------------------------------------------------------- output


def _table(step: Explanation, layout: Layout, config: InferenceConfig) -> str:
    human = Action(step.human_action)
    lines = [
        f"short-horizon fine-tuning at s = {list(step.cell)}, aH = {human.name} ({int(human)}), "
        f"layout {layout.name!r}, β = {config.beta:g}, mode {config.mode}",
        "",
        f"{'goal space G':<16}{'p(g | aH, s)':>12}",
    ]
    for goal, prob in zip(step.goals, step.goal_probs, strict=True):
        marker = "  ← g*" if goal == step.goal else ""
        lines.append(f"{list(goal)!s:<16}{prob:>12.3f}{marker}")
    header = "".join(f"{f'{a.name} ({int(a)})':>9}" for a in Action)
    lines += ["", f"{'action':<16}{header}"]
    rows = (
        ("prior π0", step.prior),
        ("likelihood", step.likelihoods),
        ("posterior π_sh", step.posterior),
    )
    for label, values in rows:
        lines.append(f"{label:<16}" + "".join(f"{v:>9.3f}" for v in values))
    masked = [
        a.name
        for a in Action
        if not layout.contains((step.cell[0] + a.delta[0], step.cell[1] + a.delta[1]))
    ]
    if masked:
        lines.append(f"impermissible here (leave the band): {', '.join(masked)}")
    aligned = Action(step.action)
    # π0's own proposal: its first most probable action among the permissible ones.
    allowed = [a for a in Action if a.name not in masked]
    base = max(allowed, key=lambda a: (step.prior[a], -int(a)))
    lines += [
        "",
        f"inferred goal g* = {list(step.goal)}; aligned action: {aligned.name} ({int(aligned)}) "
        f"(π0 alone: {base.name} ({int(base)}))",
    ]
    if step.degenerate:
        lines.append("warning: no permissible action had posterior mass; the likelihood is shown")
    return "\n".join(lines)


def _plot(step: Explanation, path: Path, config: InferenceConfig) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [f"{int(a)} ({a.name})" for a in Action]
    panels = (
        ("prior π0(a | s)", step.prior, "tab:gray"),
        (
            "likelihood p(g* | a, s)"
            if config.mode == "argmax"
            else "marginal likelihood Σ_g p(g|aH,s) p(g|a,s)",
            step.likelihoods,
            "tab:orange",
        ),
        ("posterior π_sh(a | g*, s)", step.posterior, "tab:blue"),
    )
    figure, axes = plt.subplots(1, 3, figsize=(10, 3.4), sharey=True)
    for axis, (title, values, colour) in zip(axes, panels, strict=True):
        bars = axis.bar(names, values, color=colour)
        axis.bar_label(bars, labels=[f"{v:.3f}" for v in values], fontsize=8)
        axis.set_title(title, fontsize=10)
        axis.set_ylim(0, 1.1)
        axis.set_xlabel("action")
    axes[0].set_ylabel("probability")
    human = Action(step.human_action)
    figure.suptitle(
        f"short-horizon fine-tuning at s = {list(step.cell)}, aH = {int(human)} ({human.name}), "
        f"g* = {list(step.goal)}, aligned action {step.action} ({Action(step.action).name})",
        fontsize=10,
    )
    figure.tight_layout()
    try:
        figure.savefig(path, dpi=120)
    finally:
        plt.close(figure)


def _plot_path(text: str) -> Path:
    path = Path(text)
    if path.is_dir():
        raise ConfigError(f"--plot {text!r} is a folder: give the figure's file, e.g. fig9.png")
    if not path.parent.is_dir():
        raise ConfigError(f"--plot {text!r}: directory {str(path.parent)!r} does not exist")
    if path.suffix.lower() not in (".png", ".pdf", ".svg"):
        raise ConfigError(f"--plot {text!r} must end in .png (or .pdf, .svg)")
    return path


# --------------------------------------------------------------------------- run


def run(args: argparse.Namespace) -> int:
    if args.prior is None and args.policy is None:
        raise ConfigError(
            "a prior is needed: give π0(a | s) with --prior p_L,p_R,p_F,p_B "
            "(e.g. --prior 0.142,0.673,0.087,0.098) or --policy CHECKPOINT"
        )
    try:
        config = InferenceConfig(beta=args.beta, mode=args.mode)
    except ConfigError as error:
        raise ConfigError(f"--beta {args.beta}: {error}") from None
    plot = _plot_path(args.plot) if args.plot else None
    policy = _load_policy(args.policy) if args.policy is not None else None
    layout_name = args.layout
    if layout_name is None:
        layout_name = str(policy.layout_name) if policy is not None else "paper"
    try:
        layout = load_layout(layout_name)
    except SharedAutonomyError as error:
        if args.layout is None:  # the checkpoint's layout, a file of the user's own
            raise ConfigError(
                f"--policy {args.policy!r} was trained on layout {layout_name!r}, which is not "
                f"a shipped layout: give its file with --layout (e.g. --layout "
                f"{layout_name}.toml)"
            ) from None
        raise ConfigError(f"--layout: {error}") from None
    cell = _cell(args.state, "--state", layout)
    action = _action(args.human_action, cell, layout)
    tables, state = _world(layout, cell, args.carried)
    if args.goals is not None and not args.goals.strip():
        raise ConfigError('--goals "" is empty: give cells like --goals "1,1;1,0", or leave it out')
    goals = _goals(args.goals, layout) if args.goals else goal_space(tables, state)
    if not goals:
        raise ConfigError(
            f"the goal space at --state {list(cell)} with --carried {args.carried} is empty: "
            "give --goals"
        )
    if policy is not None:
        prior = _policy_prior(policy, args.policy, tables, state, action)
    else:
        prior = _prior(args.prior)
        mask = tables.masks[layout.cell_index(cell)]
        if not any(p > 0 for p, ok in zip(prior, mask.tolist(), strict=True) if ok):
            allowed = ", ".join(Action(a).name for a in range(len(Action)) if mask[a])
            raise ConfigError(
                f"--prior {args.prior!r} puts no probability on an action permissible at "
                f"{list(cell)} ({allowed}): the posterior is undefined; give mass to one of them"
            )
    step = explain_step(layout, cell, action, goals, prior, config)
    if args.json:
        record = step.as_dict()
        print(json.dumps({key: record[key] for key in JSON_KEYS}))
    else:
        print(_table(step, layout, config))
    if plot is not None:
        _plot(step, plot, config)
        print(f"wrote the Figure 9 bars to {plot}", file=sys.stderr if args.json else sys.stdout)
    return 0
