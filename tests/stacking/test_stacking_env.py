"""The gymnasium env and the vector env actors step: contract, rewards, observations, rendering."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from actgen.config import load_config
import actgen.envs  # noqa: F401  (registers actgen/Stacking-v0)
from actgen.envs.action_sets import FixedSet, UniformSets
from actgen.envs.stacking.env import (
    CYLINDER_IDS,
    DEFAULT_SET_SIZE,
    NO_SHAPE,
    SCENE_SLOTS,
    STATE_FEATURES,
    StackingEnv,
    final_reward,
    tower_height,
)
from actgen.envs.stacking.mjcf import TABLE_TOP_Z
from actgen.envs.stacking.shapes import NUM_SHAPES
from actgen.envs.suite import get_suite

from stacking_helpers import shape_at

BIG_CUBE = shape_at("cube", -1)
SMALL_CUBE = shape_at("cube", 0)


def action(index: int, x: float = 0.0) -> dict:
    return {"index": index, "x": np.array([x], dtype=np.float32)}


def cube_set(first: int = BIG_CUBE) -> np.ndarray:
    """A set whose slot 0 holds `first` and the rest distinct small shapes."""
    others = [i for i in range(NUM_SHAPES) if i != first][: DEFAULT_SET_SIZE - 1]
    return np.array([first, *others])


@pytest.mark.parametrize("observation", ["image", "state"])
def test_the_env_passes_gymnasiums_checker(observation):
    env = gym.make("actgen/Stacking-v0", observation=observation, render_mode="rgb_array")
    check_env(env.unwrapped, skip_render_check=False)
    env.close()


def test_final_reward_is_half_the_mean_of_the_high_shapes_plus_half_the_highest():
    heights = np.array([0.33, 0.33, 1.2, 0.7])  # world z = height - 0.5: -0.17, -0.17, 0.7, 0.2
    assert final_reward(heights) == pytest.approx(0.5 * (0.7 + 0.2) / 2 + 0.5 * 1.2)
    assert final_reward(np.array([0.3, 0.4])) == pytest.approx(0.5 * 0.4)
    assert final_reward(np.array([])) == 0.0 == tower_height(np.array([]))
    assert tower_height(heights) == 1.2


def test_reset_places_two_identical_cylinders_on_the_table():
    env = StackingEnv(observation="state")
    for seed in range(5):
        env.reset(seed=seed)
        tower = env.tower
        assert tower.shapes[0].id == tower.shapes[1].id and tower.shapes[0].id in CYLINDER_IDS
        (left, right), radius = tower.centres()[:SCENE_SLOTS, 0], tower.shapes[0].scale
        assert 1.0 <= right - left <= 1.6 and -0.2 <= (left + right) / 2 <= 0.2
        np.testing.assert_allclose(tower.heights(), [radius, radius], rtol=0.01)


def test_stop_ends_the_episode_and_pays_the_final_reward():
    env = StackingEnv(observation="state")
    env.reset(seed=1, options={"action_set": cube_set()})
    _, reward, terminated, truncated, info = env.step(action(0, 0.0))
    assert (reward, terminated, "score" not in info) == (0.0, False, True)
    _, reward, terminated, truncated, info = env.step(action(env.set_size))
    heights = env.tower.heights()
    assert terminated and not truncated
    assert reward == pytest.approx(final_reward(heights))
    assert info["score"] == pytest.approx(heights.max())


def test_a_small_cube_dropped_between_the_cylinders_lands_on_the_table_and_a_repeat_changes_nothing():
    env = StackingEnv(observation="state", max_drops=3)
    env.reset(seed=2, options={"action_set": cube_set(SMALL_CUBE)})
    between = float(env.tower.centres()[:SCENE_SLOTS, 0].mean())
    env.step(action(0, between))
    half_side = env.tower.shapes[SCENE_SLOTS].scale
    np.testing.assert_allclose(env.tower.centres()[SCENE_SLOTS], [between, 0.0, TABLE_TOP_Z + half_side], atol=0.01)
    before = env.tower.centres().copy()
    _, _, terminated, _, info = env.step(action(0, -0.9))
    np.testing.assert_allclose(env.tower.centres(), before, atol=1e-9)
    assert (info["drops"], info["repeats"], terminated) == (1, 1, False)
    _, _, terminated, _, info = env.step(action(0))
    assert terminated and "score" in info and info["repeats"] == 2


def test_the_episode_ends_after_max_drops_steps():
    env = StackingEnv(observation="state", max_drops=10)
    env.reset(seed=3)
    for step in range(10):
        _, _, terminated, truncated, _ = env.step(action(step, 0.0))
        assert terminated == (step == 9) and not truncated


def test_image_observations_are_stacked_upright_grayscale_frames():
    env = StackingEnv(observation="image", frame_stack=4)
    obs, _ = env.reset(seed=4, options={"action_set": cube_set()})
    assert obs.shape == (4, 84, 84) and obs.dtype == np.uint8
    assert all(np.array_equal(frame, obs[0]) for frame in obs)
    # Upright: empty space above, the table and the cylinders in the bottom rows.
    assert obs[-1, :10].max() == 0 and obs[-1, -12:].mean() > 10
    obs, *_ = env.step(action(0, -1.0))
    assert np.array_equal(obs[0], obs[2]) and not np.array_equal(obs[2], obs[3])
    # x runs left to right: the cube dropped at x = -1 changed the left half of the frame.
    changed_columns = np.flatnonzero(np.abs(obs[3].astype(int) - obs[2]).max(axis=0) > 40)
    assert changed_columns.mean() < 84 / 2


def state_parts(env: StackingEnv, obs: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
    """A state observation as (slots [2 + max_drops, STATE_FEATURES], fraction of steps, ids)."""
    slots = obs[: (SCENE_SLOTS + env.max_drops) * STATE_FEATURES].reshape(SCENE_SLOTS + env.max_drops, STATE_FEATURES)
    return slots, float(obs[len(slots.ravel())]), obs[len(slots.ravel()) + 1 :]


def test_state_observations_describe_the_tower_by_poses_and_ids_in_drop_order():
    env = StackingEnv(observation="state")
    shapes = cube_set(SMALL_CUBE)
    obs, _ = env.reset(seed=5, options={"action_set": shapes})
    slots, used, ids = state_parts(env, obs)
    np.testing.assert_array_equal(slots[:, 0], [1, 1] + [0] * env.max_drops)
    assert np.all(slots[SCENE_SLOTS:] == 0) and used == 0 and np.all(ids == NO_SHAPE)
    for index, x in ((3, 0.5), (0, -0.5), (3, 0.0)):  # the last repeats a drop: nothing new on the tower
        obs, *_ = env.step(action(index, x))
    slots, used, ids = state_parts(env, obs)
    model_slots = [0, 1, SCENE_SLOTS + 3, SCENE_SLOTS + 0]
    np.testing.assert_array_equal(slots[:, 0], [1] * 4 + [0] * (env.max_drops - 2))
    np.testing.assert_allclose(slots[:4, 1:4], env.tower.centres()[model_slots] - [0, 0, TABLE_TOP_Z], atol=1e-6)
    np.testing.assert_allclose(slots[:4, 4:], env.tower.orientations()[model_slots], atol=1e-6)
    assert np.all(slots[4:] == 0) and used == pytest.approx(3 / env.max_drops)
    np.testing.assert_array_equal(ids, [shapes[3], shapes[0]] + [NO_SHAPE] * (env.max_drops - 2))
    assert env.observation_space.contains(obs)


def test_state_observations_hold_nothing_of_the_shapes_not_dropped():
    # two sets that share only the shape dropped give the same observations to the bit (the test
    # above shows that what there is of the dropped shapes is their poses and ids, nothing else)
    env = StackingEnv(observation="state")
    first = cube_set(SMALL_CUBE)
    second = np.array([SMALL_CUBE, *[i for i in range(NUM_SHAPES - 1, -1, -1) if i not in first][: DEFAULT_SET_SIZE - 1]])
    observations = []
    for shapes in (first, second):
        env.reset(seed=5, options={"action_set": shapes})
        obs, *_ = env.step(action(0, 0.2))
        observations.append(obs)
    np.testing.assert_array_equal(observations[0], observations[1])
    assert state_parts(env, observations[0])[2][0] == SMALL_CUBE


def test_the_suite_asks_the_policy_to_embed_the_dropped_shapes_of_state_observations():
    suite = get_suite("stacking")
    state = load_config("stacking", "smoke", ["stacking.observation=state"])
    assert suite.spec(state).observed_actions == state.stacking.max_drops
    assert suite.spec(load_config("stacking", "smoke", ["stacking.observation=image"])).observed_actions == 0


def test_reset_is_reproducible_and_draws_the_set_from_the_sampler():
    pool = np.arange(100, 200)
    first, second = (StackingEnv(UniformSets(pool, 20), observation="state") for _ in range(2))
    obs_a, info_a = first.reset(seed=7)
    obs_b, info_b = second.reset(seed=7)
    np.testing.assert_array_equal(obs_a, obs_b)
    np.testing.assert_array_equal(info_a["action_set"], info_b["action_set"])
    assert np.isin(info_a["action_set"], pool).all() and len(set(info_a["action_set"])) == 20
    _, info_c = first.reset(seed=8)
    assert not np.array_equal(info_a["action_set"], info_c["action_set"])


def test_an_action_set_of_the_wrong_size_and_an_index_past_stop_are_refused():
    env = StackingEnv(FixedSet(np.arange(20)), observation="state")
    with pytest.raises(ValueError):
        env.reset(seed=0, options={"action_set": np.arange(5)})
    env.reset(seed=0)
    for index in (-1, env.set_size + 1):
        with pytest.raises(ValueError):
            env.step(action(index))


def test_render_gives_an_rgb_frame_of_the_requested_size():
    env = StackingEnv(observation="state", render_mode="rgb_array", render_size=64)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (64, 64, 3) and frame.dtype == np.uint8 and frame.max() > 0
    env.close()


def test_the_suites_vector_env_steps_choices_with_stop_one_past_the_set():
    run = load_config("stacking", "smoke")
    suite = get_suite("stacking")
    assert (suite.name, suite.metric, suite.num_actions) == ("stacking", "height", NUM_SHAPES)
    train = suite.splits(run).train
    vector = suite.make_vector_env(run, 2, UniformSets(train, 20))
    obs = vector.reset(seed=0)
    assert obs.shape == (2, *vector.observation_space.shape)
    assert (vector.set_size, vector.head.param_dim, vector.head.stop_choice) == (20, 1, True)
    assert np.isin(vector.action_sets, train).all()
    step = vector.step(np.array([vector.set_size, 0]), np.zeros((2, 1), dtype=np.float32))
    assert list(step.terminated) == [True, False]
    (episode,) = step.episodes
    assert episode.env_index == 0 and episode.length == 1
    # Nothing was dropped: the tower is a cylinder, as tall as its radius (0.33 to 0.36 m).
    assert 0.32 < episode.score < 0.36
    vector.close()
