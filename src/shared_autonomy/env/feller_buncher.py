"""The feller-buncher cell world as a Gymnasium environment (Block II, paper §5)."""

from __future__ import annotations

import weakref
from pathlib import Path
from typing import Any, NamedTuple, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from shared_autonomy.env.actions import N_ACTIONS, Action
from shared_autonomy.env.encoding import Encoder, ObsArray, get_encoder
from shared_autonomy.env.layout import Cell, Layout, load_layout
from shared_autonomy.env.render import render_rgb, render_text
from shared_autonomy.env.world import (
    NO_HUMAN_ACTION,
    OneStep,
    WorldState,
    WorldTables,
    goal_space,
    step_one,
)
from shared_autonomy.errors import ConfigError, InvalidActionError


class MaskedDiscrete(spaces.Discrete):
    """``Discrete(4)`` whose ``sample()`` without a mask draws a permissible action.

    It asks its environment for the current action mask, so generic tools that sample
    actions (Gymnasium's ``check_env``, random agents) never trip the environment's refusal
    of impermissible moves. An explicit ``mask`` argument behaves as in ``Discrete``.
    """

    _owner: weakref.ReferenceType[Any] | None = None

    def bind(self, owner: Any) -> None:
        """Draw from ``owner.action_masks()`` from now on (held weakly)."""
        self._owner = weakref.ref(owner)

    def sample(self, mask: Any = None, probability: Any = None) -> np.int64:
        owner = self._owner() if self._owner is not None else None
        if mask is None and probability is None and owner is not None:
            mask = owner.action_masks().astype(np.int8)
        return super().sample(mask=mask, probability=probability)

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state.pop("_owner", None)
        return state


class Advance(NamedTuple):
    """One executed action of :meth:`FellerBuncherEnv.advance`: ``step()``'s results with the
    step's events in place of the info dict."""

    obs: ObsArray
    reward: float
    terminated: bool
    truncated: bool
    events: OneStep


class WorldConfig(NamedTuple):
    """The constructor arguments every form of the environment shares, checked."""

    layout: Layout
    tables: WorldTables
    encoder: Encoder
    max_steps: int


def world_settings(
    layout: str | Path | Layout,
    encoder: str,
    max_steps: int | None,
    render_mode: str | None,
    render_modes: list[str],
) -> WorldConfig:
    """Load and check the layout, encoder, step limit and render mode of an environment."""
    loaded = load_layout(layout)
    limit = loaded.max_steps if max_steps is None else int(max_steps)
    if limit < 1:
        raise ConfigError(f"max_steps = {max_steps} must be at least 1 (or None: the layout's)")
    if render_mode is not None and render_mode not in render_modes:
        raise ConfigError(f"render_mode = {render_mode!r} is not one of {render_modes}")
    return WorldConfig(loaded, WorldTables.of(loaded), get_encoder(encoder), limit)


def random_starts(tables: WorldTables, rng: np.random.Generator, n: int) -> NDArray[np.int64]:
    """Start cells drawn uniformly from the cells with neither an object nor storage."""
    free = np.ones(tables.layout.n_cells, dtype=bool)
    free[tables.goal_cells] = False
    return np.flatnonzero(free)[rng.integers(0, int(free.sum()), size=n)]


class FellerBuncherEnv(gym.Env[ObsArray, np.int64]):
    """Grab objects in a polar band of cells and unload them at a storage cell.

    ## Description
    The end-effector of a crane (a feller-buncher, or a lab arm) moves between the cells of a
    band around a fixed base: radial rings ``r ∈ 0..R-1`` and angular sectors ``θ`` in an
    integer range. Objects (trees) stand in cells; arriving at an object cell with free
    capacity grabs it, arriving at the storage cell unloads everything carried. This is the
    task layer of Yousefi, Chen and Sharf (IJRR 2025), §5.

    ## Action Space
    ``Discrete(4)`` with the paper's codes: ``0 = L`` (θ + 1), ``1 = R`` (θ − 1),
    ``2 = F`` (r + 1), ``3 = B`` (r − 1). A move that leaves the band is impermissible: it is
    masked in :meth:`action_masks` and ``info["action_mask"]``, and executing it raises
    :class:`~shared_autonomy.errors.InvalidActionError` without changing the state.
    ``action_space.sample()`` draws only permissible actions.

    ## Observation Space
    ``Box`` in [−1, 1] of float32 from the chosen encoder (``"paper"`` or ``"rich"``, see
    :mod:`shared_autonomy.env.encoding`): cell, objects carried, angular distance to the
    goal space, and the latest human action (set by :meth:`set_human_action`, or none).

    ## Starting State
    The layout's start cell, empty-handed, every object standing; with
    ``random_start=True`` a cell drawn from ``self.np_random`` among those without an object
    or the storage.

    ## Reward
    The task reward R1: ``−time_cost · duration + grab_bonus · grabbed +
    unload_bonus · unloaded (+ success_bonus on success)``, with the option durations of the
    layout: O1 (motion, arc length or ring width over speed) and O2 (grab, unload).

    ## Episode End
    Terminated when every object is stored; truncated after ``max_steps`` actions.

    ## Information
    ``action_mask`` (bool, 4), ``cell`` ``(r, θ)``, ``carried``, ``stored``, ``remaining``
    (objects still standing), ``goal_space`` (list of cells), ``option`` (``"O1"`` or
    ``"O1+O2"``), ``duration`` and ``elapsed`` (s), ``grabbed``, ``unloaded``, ``step``.

    >>> env = FellerBuncherEnv()
    >>> obs, info = env.reset(seed=0)
    >>> info["cell"], info["action_mask"].tolist(), info["goal_space"]
    ((0, 0), [True, True, True, False], [(1, 1), (1, 0), (1, 4)])
    >>> obs, reward, terminated, truncated, info = env.step(Action.F)
    >>> info["cell"], info["grabbed"], info["goal_space"], info["option"]
    ((1, 0), True, [(0, -2)], 'O1+O2')
    """

    # Gymnasium declares `metadata` as a plain class attribute; keep its shape.
    metadata = {"render_modes": ["rgb_array", "ansi"], "render_fps": 4}  # noqa: RUF012

    def __init__(
        self,
        layout: str | Path | Layout = "paper",
        encoder: str = "paper",
        max_steps: int | None = None,
        random_start: bool = False,
        render_mode: str | None = None,
    ) -> None:
        self.layout, self.tables, self.encoder, self.max_steps = world_settings(
            layout, encoder, max_steps, render_mode, self.metadata["render_modes"]
        )
        self.render_mode = render_mode
        self.random_start = bool(random_start)
        low, high = self.encoder.bounds(self.tables)
        self.observation_space = spaces.Box(low, high, dtype=np.float32)
        self.action_space: MaskedDiscrete = MaskedDiscrete(N_ACTIONS)
        self.action_space.bind(self)
        self.state = WorldState.initial(self.tables, n=1)
        self._obs_size = self.encoder.size(self.tables)

    # ------------------------------------------------------------------ gymnasium API

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[ObsArray, dict[str, Any]]:
        super().reset(seed=seed)
        if seed is not None:
            self.action_space.seed(seed)
        start = random_starts(self.tables, self.np_random, 1) if self.random_start else None
        self.state = WorldState.initial(self.tables, n=1, start=start)
        return self._observation(), self._info(None)

    def step(
        self, action: int | np.integer[Any]
    ) -> tuple[ObsArray, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, events = self.advance(action)
        return obs, reward, terminated, truncated, self._info(events)

    def advance(self, action: int | np.integer[Any]) -> Advance:
        """:meth:`step` without building the info dict (the per-step protocol's path)."""
        state, tables = self.state, self.tables
        if int(state.stored[0]) == tables.n_objects:
            raise InvalidActionError("the episode has ended (every object is stored): call reset()")
        events = step_one(tables, state, int(action))
        terminated = int(state.stored[0]) == tables.n_objects
        truncated = not terminated and int(state.steps[0]) >= self.max_steps
        return Advance(self._observation(), events.reward, terminated, truncated, events)

    def render(self) -> Any:
        if self.render_mode == "rgb_array":
            return render_rgb(self.tables, self.state)
        if self.render_mode == "ansi":
            return render_text(self.tables, self.state)
        return None

    # ------------------------------------------------------------------ shared autonomy hooks

    def action_masks(self) -> NDArray[np.bool_]:
        """Permissible actions at the current cell (the name sb3-contrib's MaskablePPO calls)."""
        mask: NDArray[np.bool_] = self.tables.masks[self.state.cell[0]].copy()
        return mask

    def set_human_action(self, action: int | None) -> None:
        """Record the human's latest direct action (``None`` clears it) for the next observation."""
        if action is None:
            self.state.human_action[0] = NO_HUMAN_ACTION
        else:
            self.state.human_action[0] = int(Action.parse(int(action)))

    @property
    def cell(self) -> Cell:
        return self.tables.cell_tuples[int(self.state.cell[0])]

    @property
    def goal_space(self) -> list[Cell]:
        """The current goal space G (paper §5.2.2)."""
        return goal_space(self.tables, self.state)

    def observe(self) -> ObsArray:
        """The observation of the current state (e.g. after :meth:`set_human_action`)."""
        return self._observation()

    def snapshot(self) -> WorldState:
        """A copy of the world state, to return to with :meth:`restore`."""
        return self.state.copy()

    def restore(self, snapshot: WorldState) -> None:
        """Return the world to ``snapshot`` (the override's "return to s")."""
        self.state.restore(snapshot)

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self.action_space.bind(self)

    # ------------------------------------------------------------------ helpers

    def _observation(self) -> ObsArray:
        return self.encoder.encode_one(self.tables, self.state, self._obs_size)

    def _info(self, events: OneStep | None) -> dict[str, Any]:
        state = self.state
        grabbed = events.grabbed if events is not None else False
        unloaded = events.unloaded if events is not None else 0
        return {
            "action_mask": self.action_masks(),
            "cell": self.cell,
            "carried": int(state.carried[0]),
            "stored": int(state.stored[0]),
            "remaining": int(state.on_ground[0].sum()),
            "goal_space": self.goal_space,
            "option": "O1+O2" if grabbed or unloaded else ("O1" if events is not None else ""),
            "duration": events.duration if events is not None else 0.0,
            "elapsed": float(state.elapsed[0]),
            "grabbed": grabbed,
            "unloaded": unloaded,
            "step": int(state.steps[0]),
        }
