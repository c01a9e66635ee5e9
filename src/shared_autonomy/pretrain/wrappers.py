"""A Gymnasium wrapper for learners without action masking (the SB3 comparison)."""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium as gym

from shared_autonomy.env import FellerBuncherEnv

NO_EVENTS: dict[str, Any] = {"option": "", "duration": 0.0, "grabbed": False, "unloaded": 0}
"""A no-op step's events in ``info`` (the world's state keys keep their values)."""


class NoopOnInvalidAction(gym.Wrapper[Any, Any, Any, Any]):
    """For learners without action masking (Stable-Baselines3 ``PPO``): an impermissible
    action leaves the world where it is, costs ``penalty`` and counts as a step of the
    episode's limit, instead of raising. MaskablePPO and our trainer never need it.

    >>> env = NoopOnInvalidAction(FellerBuncherEnv())
    >>> _ = env.reset(seed=0)
    >>> _, reward, _, _, info = env.step(3)     # B at ring 0 leaves the band
    >>> reward, info["invalid_action"], info["cell"], info["duration"]
    (-0.03, True, (0, 0), 0.0)
    """

    def __init__(self, env: gym.Env[Any, Any], penalty: float = 0.03) -> None:
        super().__init__(env)
        self.penalty = float(penalty)
        self._last_obs: Any = None
        self._last_info: dict[str, Any] = {}

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self._last_obs, self._last_info = obs, info
        return obs, info

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        inner: FellerBuncherEnv = self.env.unwrapped  # type: ignore[assignment]
        if not bool(inner.action_masks()[int(action)]):
            inner.state.steps += 1
            truncated = int(inner.state.steps[0]) >= inner.max_steps
            info = {
                **self._last_info,
                **NO_EVENTS,  # nothing happened: the last step's events are not repeated
                "invalid_action": True,
                "step": int(inner.state.steps[0]),
            }
            return self._last_obs, -self.penalty, False, truncated, info
        obs, reward, terminated, truncated, info = self.env.step(action)
        info["invalid_action"] = False
        self._last_obs, self._last_info = obs, info
        return obs, reward, terminated, truncated, info
