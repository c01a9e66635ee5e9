"""Simulated participants: a model of the person at the controller, with a plan of their own.

The paper ran ten people; a simulated study needs operators whose behaviour follows the
same instructions (paper §6.2–6.3), one set of behaviour parameters per person that does
not depend on the experiment: a person's answers depend only on what the prompt shows and
allows, never on the experiment's name (the operator does not read it).

- **A plan**: a preferred order of the objects (drawn uniformly by :mod:`.population`, so
  the base policy's habit matches it only by chance) and a **route style**: ``arc_first``
  people slew along the ring first and then reach in or out, the others reach first and
  then slew. The current goal is the first standing object of the order while the hand has
  room, the storage cell when it is full (or nothing is left standing). The person's *own*
  action at a cell is the first step of that route along a shortest path to the goal that
  does not grab another object on the way.
- **Ratings after every autonomous action** (§6.3: users rated *all* actions): +1 for the
  person's own action; for an action that is not theirs but still shortens the distance to
  their goal, +1 with probability ``leniency``, else −1; −1 for an action that moves away,
  and for one that grabs an object other than the one they are heading for. A rating is
  flipped with ``feedback_noise`` (a slip of the thumb) and skipped with ``skip_rate``.
- **Overriding is its own decision**: an action the person judged −1 is overridden with
  probability ``override_propensity`` (the paper's EXP-1 people overrode about one in
  eight non-positive actions: an override rate of 0.073 against a satisfaction of 0.423),
  and for sure when the robot proposes, from the same cell and within the same plan, a move
  it has proposed there before: the person sees the loop the override exists to break (§6.2, EXP-1).
- **Direct actions** only inside the windows the prompt opens, Boltzmann-rational toward the
  goal: ``p(a) ∝ exp(−rationality · cost(a))`` with ``cost`` the distance to the goal after
  ``a`` (+2 for grabbing another object, −0.5 for the person's own route step), and a
  ``mistake_rate`` of uniformly random permissible actions; given with ``direct_rate``.
- **Irrationalities**: a goal change mid-episode (``goal_change_rate``: the current target
  object is moved to the back of the order at a random prompt) and ``myopia`` (at a plan's
  start, the nearest standing object becomes the target instead of the preferred one).

Shortest-path distance between cells is the Manhattan distance: the band has no obstacles.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from shared_autonomy.channels import Moment, Prompt, Signals, WorldView
from shared_autonomy.env.actions import DELTAS, N_ACTIONS
from shared_autonomy.env.geometry import manhattan, next_cell
from shared_autonomy.env.layout import Cell
from shared_autonomy.errors import ConfigError
from shared_autonomy.operators.base import EpisodeStart


@dataclass(frozen=True)
class OperatorParams:
    """How one simulated participant behaves; defaults and their reasons are documented.

    The defaults are one typical person; a study draws its people from
    :class:`~shared_autonomy.operators.PopulationConfig`, whose ranges are calibrated.
    """

    leniency: float = 0.4
    """Chance of rating +1 an action that is not the person's own but approaches their goal."""
    override_propensity: float = 0.15
    """Chance of overriding an action the person judged −1 (paper EXP-1: about 1 in 8)."""
    arc_first: bool = True
    """Route style: slew along the ring first (True) or reach in/out first (False)."""
    rationality: float = 4.0
    """Boltzmann coefficient of the participant's own direct actions: with 4, an action that
    moves away is e⁸ ≈ 3,000 times less likely than one that approaches (people give
    sensible direct inputs; the mistakes are modelled by ``mistake_rate``)."""
    feedback_noise: float = 0.03
    """Chance that a rating is flipped: a slip of the thumb between neighbouring buttons."""
    skip_rate: float = 0.0
    """Chance that an action is not rated: 0, since users rated every action (§6.3)."""
    mistake_rate: float = 0.02
    """Chance that a direct action is a uniformly random permissible one."""
    direct_rate: float = 1.0
    """Chance of using an open direct-action window: 1, users were instructed to (§6.2)."""
    goal_change_rate: float = 0.1
    """Chance per episode of changing one's mind once about the next object (§3: humans
    change their goal within seconds)."""
    myopia: float = 0.0
    """Chance per plan of going for the nearest standing object instead of the preferred."""
    order: tuple[int, ...] | None = None
    """Preferred order of the object slots; ``None`` is the layout's order."""

    def __post_init__(self) -> None:
        for name in _PROBABILITIES:
            value = getattr(self, name)
            if not (isinstance(value, int | float) and 0.0 <= value <= 1.0):
                raise ConfigError(
                    f"operator field '{name}' = {value!r} must be a probability in [0, 1]"
                )
        if not (math.isfinite(self.rationality) and self.rationality >= 0):
            raise ConfigError(
                f"operator field 'rationality' = {self.rationality!r} must be a number >= 0"
            )
        if not isinstance(self.arc_first, bool):
            raise ConfigError(f"operator field 'arc_first' = {self.arc_first!r} must be a bool")
        if self.order is not None and sorted(self.order) != list(range(len(self.order))):
            raise ConfigError(
                f"operator field 'order' = {self.order!r} must be a permutation of 0..K-1"
            )


_RADIAL: tuple[bool, ...] = tuple(dtheta == 0 for _, dtheta in DELTAS.tolist())
"""``_RADIAL[a]``: action ``a`` moves between rings (F, B), not along one (L, R)."""

_PROBABILITIES = (
    "leniency",
    "override_propensity",
    "feedback_noise",
    "skip_rate",
    "mistake_rate",
    "direct_rate",
    "goal_change_rate",
    "myopia",
)


@dataclass
class _EpisodeMemory:
    rng: np.random.Generator
    objects: tuple[Cell, ...]
    storage: Cell
    order: list[int]
    change_at: int | None
    plan_target: int | None = None
    last_plan_key: tuple[int, int] = (-1, -1)
    prompts: int = 0
    seen: set[tuple[Cell, int]] = field(default_factory=set)
    """Proposals (cell, action) already shown in the current plan."""
    log: list[str] = field(default_factory=list)


class SimulatedOperator:
    """A simulated participant following :class:`OperatorParams`.

    >>> from shared_autonomy.channels import Allowed
    >>> op = SimulatedOperator(OperatorParams(feedback_noise=0.0, goal_change_rate=0.0,
    ...                                       override_propensity=1.0))
    >>> op.begin_episode(EpisodeStart("EXP-1", 0, 7, ((1, 1), (1, 0), (1, 4)), (0, -2)))
    >>> world = WorldView((0, 0), 0, 1, ((1, 1), (1, 0), (1, 4)), (0, -2),
    ...                   ((1, 1), (1, 0), (1, 4)), (True, True, True, False))
    >>> ask = Allowed(rating=True, override=True)
    >>> op.respond(Prompt(Moment.PROPOSAL, ask, world, "EXP-1", 0, 0, proposal=1))
    Signals(override=True, rating=-1, direct_action=None)
    >>> op.respond(Prompt(Moment.PROPOSAL, ask, world, "EXP-1", 0, 0, proposal=0))
    Signals(override=False, rating=1, direct_action=None)
    >>> op.own_action(world, (1, 4)), op.own_action(world, (0, -2))   # slews first: L, R
    (0, 1)
    """

    def __init__(self, params: OperatorParams | None = None, name: str = "sim", seed: int = 0):
        self.params = params or OperatorParams()
        self.name = name
        self.seed = int(seed)
        self._memory: _EpisodeMemory | None = None

    # ------------------------------------------------------------------ protocol

    def begin_episode(self, start: EpisodeStart) -> None:
        rng = np.random.default_rng([self.seed, start.seed])
        k = len(start.objects)
        order = list(self.params.order) if self.params.order is not None else list(range(k))
        if len(order) != k:
            raise ConfigError(
                f"operator {self.name!r}: field 'order' has {len(order)} entries; "
                f"the layout has {k} objects"
            )
        change_at = (
            int(rng.integers(1, 12)) if rng.random() < self.params.goal_change_rate else None
        )
        self._memory = _EpisodeMemory(rng, start.objects, start.storage, order, change_at)

    def respond(self, prompt: Prompt) -> Signals:
        memory = self._require_memory()
        memory.prompts += 1
        goal = self.current_goal(prompt.world)
        if prompt.moment is Moment.PROPOSAL:
            return self._judge(prompt, goal)
        if prompt.allowed.direct and memory.rng.random() < self.params.direct_rate:
            return Signals(direct_action=self._choose(prompt.world, goal, prompt.overridden))
        return Signals()

    def end_episode(self, success: bool) -> None:
        self._memory = None

    # ------------------------------------------------------------------ intent

    def current_goal(self, world: WorldView) -> Cell:
        """The goal this participant is heading for in ``world``."""
        memory = self._require_memory()
        standing = set(world.standing)
        plan_key = (len(standing), world.carried)
        new_plan = plan_key != memory.last_plan_key  # a grab or unload changed the world
        if new_plan:  # the trip to storage after a grab too: proposals seen before are not
            memory.last_plan_key = plan_key  # repeats of this plan
            memory.seen = set()
        if world.carried >= world.capacity or not standing:
            return world.storage
        if new_plan:
            memory.plan_target = None
            if memory.rng.random() < self.params.myopia:
                nearest = min(world.standing, key=lambda c: manhattan(world.cell, c))
                memory.plan_target = memory.objects.index(nearest)
        if memory.change_at is not None and memory.prompts >= memory.change_at:
            target = self._preferred(standing)
            memory.order.remove(target)
            memory.order.append(target)
            memory.change_at = None
            memory.plan_target = None
        if memory.plan_target is not None and memory.objects[memory.plan_target] in standing:
            return memory.objects[memory.plan_target]
        return memory.objects[self._preferred(standing)]

    def _preferred(self, standing: set[Cell]) -> int:
        memory = self._require_memory()
        return next(k for k in memory.order if memory.objects[k] in standing)

    # ------------------------------------------------------------------ decisions

    def own_action(self, world: WorldView, goal: Cell) -> int | None:
        """The first step of this person's route to ``goal``: ``None`` when already there, or
        when every shortest step grabs another object (the person's way is then a detour,
        and a step onto that object is not theirs)."""
        here = world.cell
        distance = manhattan(here, goal)
        clean = [
            a
            for a in range(N_ACTIONS)
            if world.mask[a]
            and manhattan(next_cell(here, a), goal) < distance
            and not grabs_other(world, a, goal)
        ]
        if not clean:
            return None
        # The first action of the person's style: radial ones last when they slew first.
        slew_first = self.params.arc_first
        return min(clean, key=lambda a: _RADIAL[a] == slew_first)

    def opinion(self, world: WorldView, proposal: int, goal: Cell) -> tuple[int, bool]:
        """The person's true judgement of ``proposal`` (+1/−1, before a slip of the thumb)
        and whether it was their own action. Draws the leniency coin when needed."""
        memory = self._require_memory()
        if proposal == self.own_action(world, goal):
            return 1, True
        here = world.cell
        approaches = manhattan(next_cell(here, proposal), goal) < manhattan(here, goal)
        if grabs_other(world, proposal, goal) or not approaches:
            return -1, False
        return (1 if memory.rng.random() < self.params.leniency else -1), False

    def _judge(self, prompt: Prompt, goal: Cell) -> Signals:
        memory = self._require_memory()
        if prompt.proposal is None:
            return Signals()
        opinion, _ = self.opinion(prompt.world, prompt.proposal, goal)
        rating = opinion
        if memory.rng.random() < self.params.feedback_noise:
            rating = -rating
        if memory.rng.random() < self.params.skip_rate or not prompt.allowed.rating:
            rating = 0
        shown = (prompt.world.cell, prompt.proposal)
        repeated = shown in memory.seen
        memory.seen.add(shown)
        override = (
            opinion < 0
            and prompt.allowed.override
            and (repeated or memory.rng.random() < self.params.override_propensity)
        )
        return Signals(override=override, rating=rating)

    def _choose(self, world: WorldView, goal: Cell, exclude: tuple[int, ...]) -> int:
        memory = self._require_memory()
        options = [a for a in range(N_ACTIONS) if world.mask[a] and a not in exclude]
        if not options:
            options = [a for a in range(N_ACTIONS) if world.mask[a]]
        if memory.rng.random() < self.params.mistake_rate:
            return int(options[memory.rng.integers(len(options))])
        own = self.own_action(world, goal)
        cost = np.array(
            [
                manhattan(next_cell(world.cell, a), goal)
                + 2.0 * grabs_other(world, a, goal)
                - 0.5 * (a == own)
                for a in options
            ],
            dtype=float,
        )
        weights = np.exp(-self.params.rationality * (cost - cost.min()))
        return int(options[memory.rng.choice(len(options), p=weights / weights.sum())])

    def _require_memory(self) -> _EpisodeMemory:
        if self._memory is None:
            raise ConfigError(
                f"operator {self.name!r} was asked outside an episode: call begin_episode first"
            )
        return self._memory


def grabs_other(world: WorldView, action: int, goal: Cell) -> bool:
    """``action`` lands on a standing object other than ``goal`` with room in the hand."""
    there = next_cell(world.cell, action)
    return world.carried < world.capacity and there != goal and there in world.standing
