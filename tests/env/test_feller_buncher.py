"""The single environment: Gymnasium's contract, masks, grab/unload, determinism, rendering."""

from __future__ import annotations

import pickle

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from shared_autonomy import ENV_ID
from shared_autonomy.env import Action, FellerBuncherEnv, available_layouts, load_layout
from shared_autonomy.env.greedy import greedy_actions
from shared_autonomy.env.world import WorldState, WorldTables
from shared_autonomy.errors import InvalidActionError


@pytest.mark.parametrize("layout", available_layouts())
@pytest.mark.parametrize("encoder", ["paper", "rich"])
def test_check_env_on_every_registered_layout(layout: str, encoder: str) -> None:
    env = gym.make(ENV_ID, layout=layout, encoder=encoder)
    check_env(env.unwrapped)


def _rollout(env: FellerBuncherEnv, seed: int, n: int) -> list[tuple[object, ...]]:
    obs, info = env.reset(seed=seed)
    env.action_space.seed(seed)
    trace: list[tuple[object, ...]] = [(obs.tobytes(), info["cell"])]
    for _ in range(n):
        action = env.action_space.sample()
        obs, reward, terminated, truncated, info = env.step(action)
        trace.append((obs.tobytes(), float(reward), terminated, truncated, info["cell"]))
        if terminated or truncated:
            obs, info = env.reset()
            trace.append((obs.tobytes(), info["cell"]))
    return trace


def test_same_seed_same_rollout_and_different_seed_differs() -> None:
    env = FellerBuncherEnv(layout="wide", random_start=True, max_steps=15)
    first = _rollout(env, seed=7, n=200)
    again = _rollout(FellerBuncherEnv(layout="wide", random_start=True, max_steps=15), 7, 200)
    other = _rollout(FellerBuncherEnv(layout="wide", random_start=True, max_steps=15), 8, 200)
    assert first == again
    assert first != other


@pytest.mark.parametrize("layout", available_layouts())
def test_random_rollouts_stay_in_band_and_refused_actions_change_nothing(layout: str) -> None:
    env = FellerBuncherEnv(layout=layout, random_start=True, max_steps=40)
    rng = np.random.default_rng(0)
    env.reset(seed=1)
    for _ in range(2000):
        mask = env.action_masks()
        for masked in np.flatnonzero(~mask):
            before = env.snapshot()
            with pytest.raises(InvalidActionError, match="impermissible"):
                env.step(int(masked))
            after = env.state
            for name in before.__dataclass_fields__:
                assert np.array_equal(getattr(before, name), getattr(after, name)), name
        action = int(rng.choice(np.flatnonzero(mask)))
        _, _, terminated, truncated, info = env.step(action)
        assert env.layout.contains(info["cell"])
        assert info["carried"] <= env.layout.capacity
        assert info["stored"] + info["carried"] + info["remaining"] == len(env.layout.objects)
        if terminated or truncated:
            env.reset()


def test_out_of_range_code_is_refused() -> None:
    env = FellerBuncherEnv()
    env.reset(seed=0)
    with pytest.raises(InvalidActionError, match=r"outside 0\.\.3"):
        env.step(7)


def test_grab_and_unload_counts_on_a_scripted_episode() -> None:
    env = FellerBuncherEnv(layout="paper")
    env.reset(seed=0)
    grabs = unloads = 0
    terminated = truncated = False
    while not (terminated or truncated):
        _, _, terminated, truncated, info = env.step(int(greedy_actions(env.tables, env.state)[0]))
        grabs += info["grabbed"]
        unloads += info["unloaded"]
    assert terminated and not truncated
    assert grabs == 3 and unloads == 3 and info["stored"] == 3
    with pytest.raises(InvalidActionError, match="episode has ended"):
        env.step(0)


def test_grab_needs_free_capacity_and_unload_needs_a_load() -> None:
    env = FellerBuncherEnv(layout="paper")
    env.reset(seed=0)
    _, r_grab, _, _, info = env.step(Action.F)  # [1, 0]: a tree
    assert info["grabbed"] and info["carried"] == 1 and info["goal_space"] == [(0, -2)]
    _, _, _, _, info = env.step(Action.L)  # [1, 1]: another tree, but the hand is full
    assert not info["grabbed"] and info["carried"] == 1 and info["remaining"] == 2
    expected = -0.01 * (1.5 / 0.5 + 8.0) + 0.5  # radial move 1.5 m at 0.5 m/s, then fell+grab
    assert r_grab == pytest.approx(expected)
    for action in (Action.B, Action.R, Action.R, Action.R):  # to [0, -2], the storage
        *_, info = env.step(action)
    assert info["unloaded"] == 1 and info["stored"] == 1 and info["option"] == "O1+O2"
    assert info["goal_space"] == [(1, 1), (1, 4)]


def test_capacity_two_keeps_both_goal_kinds_when_partly_loaded() -> None:
    env = FellerBuncherEnv(layout="wide")
    env.reset(seed=0)
    env.state.cell[0] = env.layout.cell_index((1, 2))
    _, _, _, _, info = env.step(Action.L)  # [1, 3]: a tree
    assert info["carried"] == 1
    assert (0, -5) in info["goal_space"] and (2, -4) in info["goal_space"]


def test_elapsed_time_and_options_in_info() -> None:
    env = FellerBuncherEnv()
    _, info = env.reset(seed=0)
    assert info["elapsed"] == 0.0 and info["option"] == ""
    _, _, _, _, info = env.step(Action.L)  # along ring 0: arc of radius 2.75 m over 18°
    assert info["option"] == "O1"
    assert info["duration"] == pytest.approx(2.75 * np.radians(18.0) / 0.5)
    assert info["elapsed"] == pytest.approx(info["duration"])


def test_truncation_at_step_limit() -> None:
    env = FellerBuncherEnv(max_steps=3)
    env.reset(seed=0)
    flags = [env.step(a)[2:4] for a in (Action.L, Action.R, Action.L)]
    assert flags == [(False, False), (False, False), (False, True)]


def test_human_action_enters_the_observation_and_clears_on_a_new_plan() -> None:
    env = FellerBuncherEnv()
    obs, _ = env.reset(seed=0)
    assert obs[-1] == 1.0  # "none"
    env.set_human_action(Action.L)
    obs = env.observe()
    assert obs[-5 + Action.L] == 1.0 and obs[-1] == 0.0
    obs, *_ = env.step(Action.L)
    assert obs[-5 + Action.L] == 1.0  # kept while the goal space is unchanged
    obs, *_ = env.step(Action.F)  # grabs [1, 1]
    assert obs[-1] == 1.0


@pytest.mark.parametrize("layout", available_layouts())
def test_rgb_render_draws_the_world(layout: str) -> None:
    env = FellerBuncherEnv(layout=layout, render_mode="rgb_array")
    env.reset(seed=0)
    image = env.render()
    assert image.shape == (320, 320, 3) and image.dtype == np.uint8
    colours = {tuple(c) for c in image.reshape(-1, 3)}
    assert {(255, 255, 255), (46, 125, 50), (141, 110, 99), (211, 47, 47)} <= colours
    env.step(int(greedy_actions(env.tables, env.state)[0]))
    assert not np.array_equal(image, env.render())


@pytest.mark.parametrize("sectors", [10, 12, 16, 20])
def test_rgb_render_draws_every_cell_of_a_band_wider_than_180_degrees(sectors: int) -> None:
    """Every cell of an 18°-wide band up to the full 360° has pixels (the angle was read in
    arctan2's (−180°, 180°], which cut the band's far sectors off, and whatever was in them:
    at 216° sector 11 was never drawn)."""
    from shared_autonomy.env import layout_from_dict
    from shared_autonomy.env.render import _pixel_map

    layout = layout_from_dict(
        {
            "name": "wrap",
            "grid": {"rings": 2, "sectors": [0, sectors - 1]},
            "task": {"start": [0, 0], "objects": [[1, sectors - 1]], "storage": [0, 2]},
        }
    )
    drawn = np.unique(_pixel_map(layout, 320).cell)
    assert set(drawn.tolist()) == {-1, *range(layout.n_cells)}


def test_ansi_render_marks_cells() -> None:
    env = FellerBuncherEnv(render_mode="ansi")
    env.reset(seed=0)
    text = env.render()
    rows = text.splitlines()
    assert rows[0].split()[1:] == [str(t) for t in range(6, -4, -1)]
    assert rows[3].split()[1:].count("T") == 3 and "@" in rows[4] and "S" in rows[4]


def test_pickle_round_trip_keeps_state() -> None:
    env = FellerBuncherEnv(layout="lab")
    env.reset(seed=3)
    env.step(int(greedy_actions(env.tables, env.state)[0]))
    clone = pickle.loads(pickle.dumps(env))
    assert clone.cell == env.cell
    assert np.array_equal(clone.observe(), env.observe())


def test_bad_constructor_arguments() -> None:
    with pytest.raises(ValueError, match="encoder 'fancy' is unknown"):
        FellerBuncherEnv(encoder="fancy")
    with pytest.raises(ValueError, match="max_steps = 0"):
        FellerBuncherEnv(max_steps=0)
    with pytest.raises(ValueError, match="render_mode = 'human'"):
        FellerBuncherEnv(render_mode="human")


@pytest.mark.parametrize("encoder", ["paper", "rich"])
def test_the_one_state_encoding_equals_the_batched_one(encoder: str) -> None:
    from shared_autonomy.env.encoding import get_encoder
    from shared_autonomy.planner import task_states

    layout = load_layout("paper")
    tables = WorldTables.of(layout)
    states = task_states(layout)
    states.human_action[...] = np.arange(states.cell.shape[0]) % 5 - 1
    code = get_encoder(encoder)
    batched = code.encode(tables, states)
    for k in range(0, states.cell.shape[0], 7):
        one = WorldState.initial(tables, 1, start=states.cell[k : k + 1])
        one.carried[...] = states.carried[k]
        one.on_ground[...] = states.on_ground[k]
        one.stored[...] = states.stored[k]
        one.human_action[...] = states.human_action[k]
        np.testing.assert_array_equal(code.encode(tables, one)[0], batched[k])
