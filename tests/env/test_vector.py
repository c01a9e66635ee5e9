"""The batched vector env: Gymnasium's vector contract and exact equivalence with single envs."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from shared_autonomy import ENV_ID
from shared_autonomy.env import FellerBuncherEnv, FellerBuncherVectorEnv
from shared_autonomy.errors import InvalidActionError


def test_make_vec_returns_the_batched_env() -> None:
    env = gym.make_vec(ENV_ID, num_envs=8, vectorization_mode="vector_entry_point", layout="lab")
    assert isinstance(env, FellerBuncherVectorEnv)
    obs, info = env.reset(seed=0)
    assert obs.shape == (8, *env.single_observation_space.shape)
    assert env.observation_space.contains(obs)
    assert info["action_mask"].shape == (8, 4)


@pytest.mark.parametrize("layout", ["paper", "wide"])
@pytest.mark.parametrize("encoder", ["paper", "rich"])
def test_vector_equals_single_envs_over_1000_random_steps(layout: str, encoder: str) -> None:
    n, seed = 6, 11
    kwargs = {"layout": layout, "encoder": encoder, "random_start": True, "max_steps": 25}
    vec = FellerBuncherVectorEnv(num_envs=n, **kwargs)
    singles = [FellerBuncherEnv(**kwargs) for _ in range(n)]
    obs, _ = vec.reset(seed=seed)
    for i, env in enumerate(singles):
        single_obs, _ = env.reset(seed=seed + i)
        assert np.array_equal(obs[i], single_obs)
    rng = np.random.default_rng(0)
    ended = np.zeros(n, dtype=bool)
    episodes = 0
    for _ in range(1000):
        masks = vec.action_masks()
        actions = np.array([rng.choice(np.flatnonzero(m)) for m in masks])
        obs, reward, terminated, truncated, _ = vec.step(actions)
        for i, env in enumerate(singles):
            if ended[i]:  # NEXT_STEP autoreset: this step resets the copy, action ignored
                single_obs, _ = env.reset()
                assert reward[i] == 0.0 and not terminated[i] and not truncated[i]
            else:
                single_obs, r, term, trunc, _ = env.step(int(actions[i]))
                assert reward[i] == r and terminated[i] == term and truncated[i] == trunc
            assert np.array_equal(obs[i], single_obs)
        ended = terminated | truncated
        episodes += int(ended.sum())
    assert episodes > 100


def test_same_step_autoreset_returns_final_obs() -> None:
    vec = FellerBuncherVectorEnv(num_envs=2, max_steps=2, autoreset_mode="SameStep")
    first, _ = vec.reset(seed=0)
    vec.step(np.array([0, 0]))
    obs, _, _, truncated, info = vec.step(np.array([0, 1]))
    assert truncated.all()
    assert np.array_equal(obs, first)  # already the next episode's start
    assert info["_final_obs"].all() and not np.array_equal(info["final_obs"], first)


def test_masked_action_in_any_copy_raises_and_changes_nothing() -> None:
    vec = FellerBuncherVectorEnv(num_envs=3)
    vec.reset(seed=0)
    before = vec.state.copy()
    with pytest.raises(InvalidActionError, match=r"action B is impermissible at cell \[0, 0\]"):
        vec.step(np.array([0, 3, 1]))
    for name in before.__dataclass_fields__:
        assert np.array_equal(getattr(before, name), getattr(vec.state, name))


def test_human_actions_reach_the_observation() -> None:
    vec = FellerBuncherVectorEnv(num_envs=2)
    vec.reset(seed=0)
    vec.set_human_actions([2, -1])
    obs = vec.observe()
    assert obs[0, -5 + 2] == 1.0 and obs[1, -1] == 1.0
    with pytest.raises(InvalidActionError, match="human actions"):
        vec.set_human_actions([5, 0])


def test_seed_list_and_bad_arguments() -> None:
    vec = FellerBuncherVectorEnv(num_envs=2, random_start=True)
    a, _ = vec.reset(seed=[3, 4])
    b, _ = vec.reset(seed=3)
    assert np.array_equal(a, b)
    with pytest.raises(ValueError, match="seed has 1 entries"):
        vec.reset(seed=[1])
    with pytest.raises(ValueError, match="num_envs = 0"):
        FellerBuncherVectorEnv(num_envs=0)
    with pytest.raises(ValueError, match="DISABLED"):
        FellerBuncherVectorEnv(num_envs=1, autoreset_mode="Disabled")


@pytest.mark.parametrize("mode", ["vector_entry_point", None])
def test_random_agents_draw_permissible_actions_in_every_copy(mode: str | None) -> None:
    """The batch space was a plain MultiDiscrete: its sample() met a masked action at once."""
    env = (
        gym.make_vec(ENV_ID, num_envs=4, vectorization_mode=mode)
        if mode
        else FellerBuncherVectorEnv(num_envs=4)
    )
    env.reset(seed=0)
    for _ in range(300):
        env.step(env.action_space.sample())
    explicit = env.action_space.sample(
        mask=tuple(np.array([1, 0, 0, 0], np.int8) for _ in range(4))
    )
    assert explicit.tolist() == [0, 0, 0, 0]  # an explicit mask behaves as in MultiDiscrete


@pytest.mark.parametrize("copy_of", ["pickle", "deepcopy"])
def test_a_copied_vector_env_samples_from_its_own_masks(copy_of: str) -> None:
    """The batch sampler's link to its environment is a weak reference, dropped when
    pickled: a copy's sample() drew masked actions and step() raised (the single env already
    rebound it)."""
    import copy
    import pickle

    vec = FellerBuncherVectorEnv(num_envs=3)
    vec.reset(seed=0)
    twin = pickle.loads(pickle.dumps(vec)) if copy_of == "pickle" else copy.deepcopy(vec)
    for _ in range(200):
        twin.step(twin.action_space.sample())  # raises on a masked action


@pytest.mark.parametrize("name", ["SAME_STEP", "same_step", "SameStep", "same-step"])
def test_autoreset_mode_by_its_name_in_any_case(name: str) -> None:
    from gymnasium.vector import AutoresetMode

    assert FellerBuncherVectorEnv(autoreset_mode=name).autoreset_mode is AutoresetMode.SAME_STEP


def test_an_unknown_autoreset_mode_names_the_valid_ones() -> None:
    with pytest.raises(ValueError, match=r"autoreset_mode = 'later' .* NEXT_STEP or SAME_STEP"):
        FellerBuncherVectorEnv(autoreset_mode="later")
