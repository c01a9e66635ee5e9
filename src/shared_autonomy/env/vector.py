"""N copies of the cell world stepped in one numpy operation, as a Gymnasium ``VectorEnv``.

This is the id's ``vector_entry_point``::

    gymnasium.make_vec("shared_autonomy/FellerBuncher-v0", num_envs=1024,
                       vectorization_mode="vector_entry_point")

With the same seeds (copy ``i`` gets ``seed + i``, as Gymnasium's own vector envs do) it
produces exactly the trajectories of ``num_envs`` single environments.

>>> env = FellerBuncherVectorEnv(num_envs=3)
>>> obs, info = env.reset(seed=0)
>>> obs.shape, info["action_mask"][:, 3].tolist()        # B is masked at the start cell
((3, 47), [False, False, False])
>>> obs, reward, terminated, truncated, info = env.step(np.array([2, 0, 1]))
>>> info["grabbed"].tolist()                              # F from [0, 0] reaches the tree at [1, 0]
[True, False, False]
"""

from __future__ import annotations

import weakref
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from numpy.typing import NDArray

from shared_autonomy.env.actions import N_ACTIONS
from shared_autonomy.env.encoding import ObsArray
from shared_autonomy.env.feller_buncher import random_starts, world_settings
from shared_autonomy.env.layout import Layout
from shared_autonomy.env.render import render_rgb, render_text
from shared_autonomy.env.world import NO_HUMAN_ACTION, WorldState, step_world
from shared_autonomy.errors import ConfigError, InvalidActionError


class MaskedMultiDiscrete(spaces.MultiDiscrete):
    """The batch of ``Discrete(4)``: its ``sample()`` without a mask draws a permissible
    action in every copy, as :class:`~shared_autonomy.env.feller_buncher.MaskedDiscrete` does
    for one (random agents never trip the refusal of an impermissible move)."""

    _owner: weakref.ReferenceType[Any] | None = None

    def bind(self, owner: Any) -> None:
        """Draw from ``owner.action_masks()`` (one row per copy) from now on (held weakly)."""
        self._owner = weakref.ref(owner)

    def sample(self, mask: Any = None, probability: Any = None) -> NDArray[np.int64]:
        owner = self._owner() if self._owner is not None else None
        if mask is None and probability is None and owner is not None:
            mask = tuple(row.astype(np.int8) for row in owner.action_masks())
        return super().sample(mask=mask, probability=probability)

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state.pop("_owner", None)
        return state


class FellerBuncherVectorEnv(VectorEnv[ObsArray, NDArray[np.int64], NDArray[Any]]):
    """A batch of :class:`~shared_autonomy.env.FellerBuncherEnv` copies sharing one layout.

    Same kwargs as the single environment, plus ``num_envs`` and ``autoreset_mode``
    (``NEXT_STEP``, Gymnasium's default, or ``SAME_STEP``, which returns the first
    observation of the next episode at once and the terminal one in
    ``info["final_obs"]``). ``info`` holds arrays with one row per copy: ``action_mask``,
    ``grabbed``, ``unloaded``, ``stored``, ``carried``, ``duration``, ``elapsed``, ``step``.
    """

    metadata = {  # noqa: RUF012 (Gymnasium declares it as a plain class attribute)
        "render_modes": ["rgb_array", "ansi"],
        "autoreset_mode": AutoresetMode.NEXT_STEP,
    }

    def __init__(
        self,
        num_envs: int = 1,
        layout: str | Path | Layout = "paper",
        encoder: str = "paper",
        max_steps: int | None = None,
        random_start: bool = False,
        render_mode: str | None = None,
        autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP,
    ) -> None:
        if num_envs < 1:
            raise ConfigError(f"num_envs = {num_envs} must be at least 1")
        self.num_envs = int(num_envs)
        self.layout, self.tables, self.encoder, self.max_steps = world_settings(
            layout, encoder, max_steps, render_mode, self.metadata["render_modes"]
        )
        self.random_start = bool(random_start)
        self.render_mode = render_mode
        self.autoreset_mode = _autoreset_mode(autoreset_mode)
        if self.autoreset_mode is AutoresetMode.DISABLED:
            raise ConfigError(
                "autoreset_mode = DISABLED is not supported: use NEXT_STEP or SAME_STEP"
            )
        self.metadata = {**self.metadata, "autoreset_mode": self.autoreset_mode}
        low, high = self.encoder.bounds(self.tables)
        self.single_observation_space = spaces.Box(low, high, dtype=np.float32)
        self.single_action_space = spaces.Discrete(N_ACTIONS)
        self.observation_space = spaces.Box(
            np.tile(low, (self.num_envs, 1)), np.tile(high, (self.num_envs, 1)), dtype=np.float32
        )
        self.action_space: MaskedMultiDiscrete = MaskedMultiDiscrete(
            np.full(self.num_envs, N_ACTIONS)
        )
        self.action_space.bind(self)
        self.state = WorldState.initial(self.tables, self.num_envs)
        self._rngs = [seeding.np_random(None)[0] for _ in range(self.num_envs)]
        self._ended = np.zeros(self.num_envs, dtype=bool)
        self._obs = np.empty((self.num_envs, self.encoder.size(self.tables)), dtype=np.float32)

    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[ObsArray, dict[str, Any]]:
        if seed is not None or not hasattr(self, "_seeded"):
            seeds = (
                [seed + i for i in range(self.num_envs)]
                if isinstance(seed, int)
                else (seed if seed is not None else [None] * self.num_envs)
            )
            if len(seeds) != self.num_envs:
                raise ConfigError(
                    f"seed has {len(seeds)} entries; expected num_envs = {self.num_envs}"
                )
            self._rngs = [seeding.np_random(s)[0] for s in seeds]
            self._seeded = True
        self.state.reset_rows(np.ones(self.num_envs, dtype=bool), self.tables, self._starts(None))
        self._ended[:] = False
        return self._observation(), self._info(None)

    def step(
        self, actions: NDArray[np.int64]
    ) -> tuple[ObsArray, NDArray[np.float64], NDArray[np.bool_], NDArray[np.bool_], dict[str, Any]]:
        actions = np.asarray(actions, dtype=np.int64).reshape(self.num_envs)
        tables, state = self.tables, self.state
        resetting = self._ended.copy() if self.autoreset_mode is AutoresetMode.NEXT_STEP else None
        if resetting is not None and resetting.any():
            # These copies ended last step: their action is ignored and they start anew. A
            # permissible placeholder keeps the batched step free of branches.
            actions = np.where(resetting, tables.masks[state.cell].argmax(axis=1), actions)
        events = step_world(tables, state, actions)
        terminated = state.done(tables)
        truncated = ~terminated & (state.steps >= self.max_steps)
        reward = events.reward
        info = self._info(events)
        if resetting is not None:
            if resetting.any():
                self._reset_rows(resetting)
                reward = np.where(resetting, 0.0, reward)
                info["grabbed"] = info["grabbed"] & ~resetting
                info["unloaded"] = np.where(resetting, 0, info["unloaded"])
                info["duration"] = np.where(resetting, 0.0, info["duration"])
                terminated &= ~resetting
                truncated &= ~resetting
            self._ended = terminated | truncated
            return self._observation(), reward, terminated, truncated, self._info_refresh(info)
        ended = terminated | truncated
        if ended.any():
            info["final_obs"] = self._observation().copy()
            info["_final_obs"] = ended.copy()
            self._reset_rows(ended)
        return self._observation(), reward, terminated, truncated, self._info_refresh(info)

    def action_masks(self) -> NDArray[np.bool_]:
        """Permissible actions of every copy, ``(num_envs, 4)``."""
        return self.tables.masks[self.state.cell].copy()

    def set_human_actions(self, actions: NDArray[np.int64] | list[int]) -> None:
        """Record each copy's latest human action (−1 for none) for the next observation."""
        codes = np.asarray(actions, dtype=np.int64).reshape(self.num_envs)
        if np.any((codes < NO_HUMAN_ACTION) | (codes >= N_ACTIONS)):
            raise InvalidActionError("human actions must be -1 (none) or a code in 0..3")
        self.state.human_action[...] = codes

    def observe(self) -> ObsArray:
        """Observations of the current states (e.g. after :meth:`set_human_actions`)."""
        return self._observation()

    def render(self) -> tuple[Any, ...] | None:
        if self.render_mode == "rgb_array":
            return tuple(render_rgb(self.tables, self.state, i) for i in range(self.num_envs))
        if self.render_mode == "ansi":
            return tuple(render_text(self.tables, self.state, i) for i in range(self.num_envs))
        return None

    # ------------------------------------------------------------------ helpers

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self.action_space.bind(self)  # a copy's sampler draws from the copy's masks

    def _starts(self, rows: NDArray[np.bool_] | None) -> NDArray[np.int64] | None:
        if not self.random_start:
            return None
        chosen = range(self.num_envs) if rows is None else np.flatnonzero(rows)
        return np.array(
            [random_starts(self.tables, self._rngs[i], 1)[0] for i in chosen], dtype=np.int64
        )

    def _reset_rows(self, rows: NDArray[np.bool_]) -> None:
        self.state.reset_rows(rows, self.tables, self._starts(rows))

    def _observation(self) -> ObsArray:
        return self.encoder.encode(self.tables, self.state, out=self._obs).copy()

    def _info(self, events: Any) -> dict[str, Any]:
        n = self.num_envs
        return {
            "grabbed": events.grabbed if events is not None else np.zeros(n, dtype=bool),
            "unloaded": events.unloaded if events is not None else np.zeros(n, dtype=np.int64),
            "duration": events.duration if events is not None else np.zeros(n),
            **self._info_refresh({}),
        }

    def _info_refresh(self, info: dict[str, Any]) -> dict[str, Any]:
        state = self.state
        info.update(
            action_mask=self.action_masks(),
            stored=state.stored.copy(),
            carried=state.carried.copy(),
            elapsed=state.elapsed.copy(),
            step=state.steps.copy(),
        )
        return info


def _autoreset_mode(value: str | AutoresetMode) -> AutoresetMode:
    """``value`` as Gymnasium's mode: the member, its value (``"NextStep"``) or its name in
    any case (``"NEXT_STEP"``, ``"same_step"``)."""
    if isinstance(value, AutoresetMode):
        return value
    key = str(value).replace("_", "").replace("-", "").lower()
    for mode in AutoresetMode:
        if key in (mode.name.replace("_", "").lower(), str(mode.value).lower()):
            return mode
    raise ConfigError(
        f"autoreset_mode = {value!r} is not an autoreset mode: use NEXT_STEP or SAME_STEP "
        "(gymnasium.vector.AutoresetMode)"
    )
