"""The paper's "pre-trained, intentionally sub-optimal" base policy π0 (§7.1), made by rule.

The paper fine-tunes a π0 that was pre-trained in simulation, without a human, and left
sub-optimal on purpose: at the start ``[0, 0]`` it turns right, away from every object
(prior ``[0.142, 0.673, 0.087, 0.098]``). PPO on our world does not stop anywhere like
that: its greedy episode jumps from looping to the planner's optimum within one update. So
the sub-optimality is put in by a documented handicap after PPO, the same for every layout:

1. **Pre-training without a human** (:func:`shared_autonomy.pretrain.pretrain` with the
   operators disabled): the human-action part of the input is "none" throughout. The
   policy reads the ``rich`` observation (the paper's task state plus which objects stand
   and the radial distance to the nearest goal): the ``paper`` observation gives the same
   input to states in which one person wants different actions (it shows only the angular
   distance to the *nearest* goal), so no policy reading it can learn a person's order of
   the objects, and the long-horizon fine-tuning would have nothing to learn it into.
2. **A naive demonstrator** with two habits a novice crane operator has:

   - *nearest first*: it heads for the nearest goal of G (the encoder's own rule: Manhattan
     distance, ties to the lower candidate index), not for the order that suits the task;
   - *swing at mid reach*: it slews only on its habit ring (default the middle ring,
     ``rings // 2``); an angular move on any other ring costs it ``1 + swing_penalty``
     steps, so it reaches out to that ring, swings, and comes back in.

   At every task state it ranks the permissible actions by its cost-to-go; π0's target is
   the paper's prior sorted, ``(0.673, 0.142, 0.098, 0.087)``, given by rank and
   renormalised over the permissible actions. At the start state the rank is the paper's
   own: the action that leads farthest from every object first, and the weights are the
   paper's prior's for the actions permissible there (``HabitConfig.start_prior``; on the
   ``paper`` layout R, L, F get 0.673, 0.142, 0.087 → ``[0.157, 0.746, 0.096, 0]``, the
   paper's prior renormalised over L, R, F).
3. **Imitation**: π0's actor is fitted to those targets by cross-entropy (full batch,
   Adam, a fixed number of steps; deterministic), each task state weighted by how often the
   target policy visits it from the start (its discounted occupancy, computed exactly on the
   planner's state space) plus a small uniform share, because the ``paper`` observation
   aliases task states and the states on the way matter most. The critic is fitted to the
   target policy's own value of the task reward (exact policy evaluation, γ = 0.99), so
   the first long-horizon update starts from a consistent ``V_φ``.
4. **No reading of human input yet**: the first-layer weights of the four human-action
   inputs are set equal to those of "none", so that π0(·|s, a_H) = π0(·|s) for every
   ``a_H``: a policy that has never met a person ignores what they press until the
   long-horizon updates teach it otherwise.

Nothing here is fitted to a study figure: the habits, the ring and the penalty are the rule.

>>> import numpy as np
>>> from shared_autonomy.env.layout import load_layout
>>> targets = demonstrator_targets(load_layout("paper"), HabitConfig())
>>> targets.probs[targets.start].round(3).tolist()
[0.157, 0.746, 0.096, 0.0]
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from numpy.typing import NDArray

from shared_autonomy.env.actions import N_ACTIONS, Action
from shared_autonomy.env.encoding import get_encoder, nearest_goal
from shared_autonomy.env.layout import Layout
from shared_autonomy.env.world import WorldState, WorldTables
from shared_autonomy.errors import ConfigError
from shared_autonomy.planner import state_space_index, state_space_model, task_states
from shared_autonomy.policy import Policy

F64 = NDArray[np.float64]

#: The paper's §7.1 prior at ``[0, 0]`` of its layout, by action (L, R, F, B; B is impermissible).
PAPER_PRIOR = (0.142, 0.673, 0.087, 0.098)
#: The same, sorted: the rank weights of the demonstrator's actions.
PAPER_PRIOR_SORTED = (0.673, 0.142, 0.098, 0.087)

_ANGULAR = (Action.L, Action.R)


@dataclass(frozen=True)
class HabitConfig:
    """The handicap of the sub-optimal base policy (see the module docstring)."""

    swing_ring: int | None = None
    """Ring the demonstrator slews on; ``None`` is the middle ring, ``rings // 2``."""
    swing_penalty: float = 10.0
    """Extra cost, in steps, of an angular move off the habit ring."""
    rank_weights: tuple[float, float, float, float] = PAPER_PRIOR_SORTED
    """Target probability of the demonstrator's 1st..4th choice (paper §7.1, sorted)."""
    start_prior: tuple[float, float, float, float] = PAPER_PRIOR
    """The target at the start, by action (L, R, F, B): its weights of the actions
    permissible at the layout's start, sorted, go to them by rank, farthest from every
    object first. On the ``paper`` layout (B impermissible) that is the paper's prior itself,
    renormalised over L, R, F."""
    coverage: float = 0.02
    """Share of the imitation weight spread uniformly over all task states."""
    steps: int = 3000
    """Full-batch Adam steps of the imitation."""
    learning_rate: float = 3e-3
    gamma: float = 0.99
    """Discount of the occupancy and of the critic's policy evaluation (paper: 0.99)."""

    def __post_init__(self) -> None:
        weights = self.rank_weights
        if (
            len(weights) != N_ACTIONS
            or not all(math.isfinite(w) and w > 0 for w in weights)
            or list(weights) != sorted(weights)[::-1]
        ):
            raise ConfigError(
                f"HabitConfig.rank_weights = {weights!r} must be 4 positive numbers, largest first"
            )
        start = self.start_prior
        if len(start) != N_ACTIONS or not all(math.isfinite(w) and w > 0 for w in start):
            raise ConfigError(
                f"HabitConfig.start_prior = {start!r} must be 4 positive numbers (L, R, F, B)"
            )
        if not (math.isfinite(self.swing_penalty) and self.swing_penalty >= 0):
            raise ConfigError(f"HabitConfig.swing_penalty = {self.swing_penalty} must be >= 0")
        if not 0 <= self.coverage <= 1:
            raise ConfigError(f"HabitConfig.coverage = {self.coverage} must be in [0, 1]")
        if self.steps < 1 or self.learning_rate <= 0 or not 0 < self.gamma < 1:
            raise ConfigError(
                "HabitConfig: steps must be >= 1, learning_rate > 0 and gamma in (0, 1)"
            )

    def ring(self, layout: Layout) -> int:
        ring = layout.rings // 2 if self.swing_ring is None else self.swing_ring
        if not 0 <= ring < layout.rings:
            raise ConfigError(
                f"HabitConfig.swing_ring = {self.swing_ring} is outside rings 0..{layout.rings - 1}"
            )
        return ring


@dataclass(frozen=True, eq=False)
class DemonstratorTargets:
    """π0's target at every task state (:func:`~shared_autonomy.planner.task_states` order)."""

    states: WorldState
    probs: F64
    """``(S, 4)``: the rank weights over the permissible actions."""
    mask: NDArray[np.bool_]
    start: int
    """Row of the layout's start state (nothing carried, everything standing)."""


def _habit_costs(tables: WorldTables, ring: int, penalty: float) -> tuple[F64, F64]:
    """Per-move costs ``(C, 4)`` and all-pairs cost-to-go ``(C, C)`` under the swing habit."""
    n = tables.layout.n_cells
    cost = np.ones((n, N_ACTIONS))
    off_ring = tables.cells[:, 0] != ring
    for action in _ANGULAR:
        cost[:, action] += np.where(off_ring, penalty, 0.0)
    togo = np.full((n, n), np.inf)
    np.fill_diagonal(togo, 0.0)
    allowed = tables.next_cell >= 0
    following = np.maximum(tables.next_cell, 0)
    for _ in range(n):  # Bellman–Ford: at most n − 1 relaxations
        through = np.where(allowed[:, :, None], cost[:, :, None] + togo[following], np.inf)
        better = np.minimum(togo, through.min(axis=1))
        if np.array_equal(better, togo):
            break
        togo = better
    return cost, togo


def _by_rank(scores: F64, mask: NDArray[np.bool_], weights: tuple[float, ...]) -> F64:
    """The rank weights given to the actions in descending ``scores``, masked, renormalised."""
    order = np.argsort(-np.where(mask, scores, -np.inf), axis=1, kind="stable")
    probs = np.zeros(scores.shape)
    rows = np.arange(scores.shape[0])
    for rank, weight in enumerate(weights):
        probs[rows, order[:, rank]] = weight
    probs = np.where(mask, probs, 0.0)
    normalised: F64 = probs / probs.sum(axis=1, keepdims=True)
    return normalised


def demonstrator_targets(layout: Layout, config: HabitConfig) -> DemonstratorTargets:
    """The naive demonstrator's soft policy at every task state (module docstring, step 2)."""
    tables = WorldTables.of(layout)
    states = task_states(layout)
    mask = tables.masks[states.cell]
    cost, togo = _habit_costs(tables, config.ring(layout), config.swing_penalty)
    goal_cell = tables.goal_cells[np.maximum(nearest_goal(tables, states), 0)]
    following = tables.next_cell[states.cell]
    q = -cost[states.cell] - togo[np.maximum(following, 0), goal_cell[:, None]]
    probs = _by_rank(np.where(following >= 0, q, -np.inf), mask, config.rank_weights)
    start = int(
        np.flatnonzero(
            (states.cell == tables.start) & (states.carried == 0) & states.on_ground.all(axis=1)
        )[0]
    )
    objects = np.array(layout.objects)
    after = tables.next_cell[tables.start]
    away = np.array(
        [np.abs(tables.cells[c] - objects).sum(axis=1).min() if c >= 0 else -np.inf for c in after]
    )
    permissible = mask[start]
    weights = sorted((w for w, ok in zip(config.start_prior, permissible, strict=True) if ok))
    probs[start] = _by_rank(away[None, :], mask[start : start + 1], tuple(weights[::-1]))[0]
    return DemonstratorTargets(states, probs, mask, start)


def _occupancy_and_value(
    layout: Layout, targets: DemonstratorTargets, gamma: float
) -> tuple[F64, F64]:
    """Discounted occupancy from the start and the task-reward value, per task state."""
    model = state_space_model(layout)
    index = state_space_index(layout, targets.states)
    n = model.next_state.shape[0]
    policy = np.zeros((n, N_ACTIONS))
    policy[index] = targets.probs
    following = np.maximum(model.next_state, 0)
    live = ~model.terminal
    value = np.zeros(n)
    for _ in range(2000):
        new = np.where(live, (policy * (model.reward + gamma * value[following])).sum(axis=1), 0.0)
        if np.max(np.abs(new - value)) < 1e-10:
            value = new
            break
        value = new
    occupancy = np.zeros(n)
    mass = np.zeros(n)
    mass[index[targets.start]] = 1.0
    for _ in range(layout.max_steps):
        occupancy += mass
        flow = np.zeros(n)
        np.add.at(flow, following.ravel(), (mass[:, None] * policy).ravel())
        mass = gamma * np.where(live, flow, 0.0)
    return occupancy[index], value[index]


@dataclass(frozen=True)
class ShapingReport:
    """What :func:`make_suboptimal` did."""

    actor_loss: float
    """Weighted cross-entropy to the targets at the end."""
    critic_loss: float
    """Weighted squared error to the target policy's value at the end."""
    start_prior: tuple[float, ...]
    """π0 at the layout's start state afterwards."""


def make_suboptimal(
    policy: Policy, layout: Layout, config: HabitConfig | None = None
) -> ShapingReport:
    """Give ``policy`` (in place) the handicap of the module docstring, steps 2–4."""
    config = config if config is not None else HabitConfig()
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # full-batch steps on a few hundred rows: threads only add waiting
    try:
        return _shape(policy, layout, config)
    finally:
        torch.set_num_threads(threads)


def _shape(policy: Policy, layout: Layout, config: HabitConfig) -> ShapingReport:
    tables = WorldTables.of(layout)
    targets = demonstrator_targets(layout, config)
    occupancy, value = _occupancy_and_value(layout, targets, config.gamma)
    weight = occupancy / occupancy.sum() * (1 - config.coverage) + config.coverage / len(occupancy)
    obs = torch.from_numpy(get_encoder(policy.encoder_name).encode(tables, targets.states))
    mask = torch.from_numpy(targets.mask)
    target = torch.from_numpy(targets.probs).float()
    w = torch.from_numpy(weight).float()
    v_target = torch.from_numpy(value).float()
    optimiser = torch.optim.Adam(policy.net.parameters(), lr=config.learning_rate)
    for _ in range(config.steps):
        logp = policy.torch_log_probs(obs, mask).masked_fill(~mask, 0.0)
        actor = -(w * (target * logp).sum(dim=1)).sum()
        critic = (w * (policy.torch_values(obs) - v_target) ** 2).sum()
        optimiser.zero_grad(set_to_none=True)
        (actor + critic).backward()  # type: ignore[no-untyped-call]
        optimiser.step()
    _ignore_human_input(policy, tables)
    policy.refresh()
    start_obs = obs[targets.start : targets.start + 1].numpy()
    prior = policy.probabilities(start_obs, targets.mask[targets.start : targets.start + 1])[0]
    return ShapingReport(float(actor.item()), float(critic.item()), tuple(float(p) for p in prior))


def _ignore_human_input(policy: Policy, tables: WorldTables) -> None:
    """Make every human-action input act as "none" (module docstring, step 4)."""
    first = tables.layout.n_cells + 2  # the human one-hot follows cell, carried and dθ
    none = first + N_ACTIONS
    with torch.no_grad():
        for net in (policy.net.actor, policy.net.critic):
            layer = next(m for m in net if isinstance(m, torch.nn.Linear))
            layer.weight[:, first:none] = layer.weight[:, none : none + 1]


@dataclass
class SuboptimalResult:
    """The base policy of :func:`pretrain_suboptimal` and how it was made."""

    policy: Policy
    pretrain_steps: int
    """Environment steps of the PPO pre-training (step 1)."""
    pretrain_solved: bool
    """The PPO policy was solved before the handicap was applied."""
    report: ShapingReport
    greedy_steps: int
    """Steps of the greedy episode (``argmax π0``, no human) from the start."""
    greedy_success: bool
    optimal_steps: int
    """Steps of the planner's optimal plan."""

    def metadata(self, layout: Layout, habit: HabitConfig) -> dict[str, object]:
        return {
            "trainer": "shared_autonomy.suboptimal",
            "recipe": "PPO without a human, then the nearest-first / mid-reach-swing handicap",
            "layout": layout.name,
            "habit": {
                "swing_ring": habit.ring(layout),
                "swing_penalty": habit.swing_penalty,
                "rank_weights": list(habit.rank_weights),
                "coverage": habit.coverage,
                "steps": habit.steps,
                "learning_rate": habit.learning_rate,
                "start_prior": list(habit.start_prior),
                "gamma": habit.gamma,
            },
            "pretrain_steps": self.pretrain_steps,
            "pretrain_solved": self.pretrain_solved,
            "start_prior": list(self.report.start_prior),
            "greedy_steps": self.greedy_steps,
            "greedy_success": self.greedy_success,
            "optimal_steps": self.optimal_steps,
        }


def greedy_episode(policy: Policy, layout: Layout) -> tuple[int, bool]:
    """Steps and success of ``argmax π0`` from the layout's start, without human input."""
    from shared_autonomy.env.feller_buncher import FellerBuncherEnv

    env = FellerBuncherEnv(layout=layout, encoder=policy.encoder_name)
    obs, info = env.reset(seed=0)
    for step in range(1, layout.max_steps + 1):
        probs = policy.probabilities(obs[None], info["action_mask"][None])[0]
        obs, _, terminated, truncated, info = env.step(int(np.argmax(probs)))
        if terminated or truncated:
            return step, bool(terminated)
    return layout.max_steps, False


def pretrain_suboptimal(
    layout: str = "paper",
    seed: int = 0,
    encoder: str = "rich",
    total_steps: int = 1_000_000,
    habit: HabitConfig | None = None,
) -> SuboptimalResult:
    """The whole recipe of the module docstring: PPO without a human (stopped at the first
    solved evaluation, or at ``total_steps``) on the ``encoder`` observation, then
    :func:`make_suboptimal`. Deterministic: the same arguments give bit-identical weights."""
    from shared_autonomy.env.layout import load_layout
    from shared_autonomy.planner import optimal_plan
    from shared_autonomy.pretrain import OperatorModelConfig, PretrainConfig, pretrain

    habit = habit if habit is not None else HabitConfig()
    loaded = load_layout(layout)
    config = PretrainConfig(
        layout=layout,
        encoder=encoder,
        seed=seed,
        total_steps=total_steps,
        stop_at_target=True,
        operator=OperatorModelConfig(enabled=False),
    )
    trained = pretrain(config)
    report = make_suboptimal(trained.policy, loaded, habit)
    steps, success = greedy_episode(trained.policy, loaded)
    return SuboptimalResult(
        trained.policy,
        trained.env_steps,
        trained.reached_target,
        report,
        steps,
        success,
        optimal_plan(loaded).steps,
    )
