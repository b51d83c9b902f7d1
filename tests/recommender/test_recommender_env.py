"""The gymnasium env and the vectorised env: the env contract, determinism and episode ends."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import actgen.envs  # noqa: F401  (registers the gymnasium ids)
from actgen.envs.action_sets import UniformSets
from actgen.envs.recommender.env import RecommenderEnv, RecommenderVector
from actgen.splits import reference_splits

TRAIN_SET_SIZE = 500


@pytest.fixture(scope="module")
def train_products() -> np.ndarray:
    return reference_splits("reco_rnd").train


def run_vector(env: RecommenderVector, steps: int, seed: int):
    """Random choices for `steps` steps: the step results and the finished episodes."""
    rng = np.random.default_rng(seed)
    results, episodes = [], []
    for _ in range(steps):
        result = env.step(rng.integers(0, env.set_size, env.num_envs))
        results.append(result)
        episodes += result.episodes
    return results, episodes


def test_registered_env_passes_gymnasiums_checker():
    env = gym.make("actgen/Recommender-v0")
    check_env(env.unwrapped)
    assert env.observation_space.shape == (16,) and env.observation_space.dtype == np.float32
    assert env.action_space.n == 10_000


def test_env_with_sampled_sets_passes_gymnasiums_checker(train_products):
    env = gym.make("actgen/Recommender-v0", action_sampler=UniformSets(train_products, TRAIN_SET_SIZE))
    check_env(env.unwrapped)
    assert env.action_space.n == TRAIN_SET_SIZE


def test_env_episode_info_and_score(train_products):
    env = RecommenderEnv(UniformSets(train_products, TRAIN_SET_SIZE), max_steps=30)
    for seed in range(20):
        obs, info = env.reset(seed=seed)
        action_set = info["action_set"]
        assert action_set.dtype == np.int64 and np.isin(action_set, train_products).all()
        rewards, done, length = [], False, 0
        while not done:
            obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
            rewards.append(reward)
            length += 1
            done = terminated or truncated
            assert ("score" in info) == done
            np.testing.assert_array_equal(info["action_set"], action_set)
            assert 0.0129 < info["click_probability"] < 0.7312
        assert not (terminated and truncated)
        assert truncated == (length == 30 and not terminated)
        assert info["score"] == pytest.approx(np.mean(rewards))


def test_env_override_of_the_action_set():
    env = RecommenderEnv(UniformSets(np.arange(100), 5))
    _, info = env.reset(seed=0, options={"action_set": [9, 8, 7, 6, 5]})
    np.testing.assert_array_equal(info["action_set"], [9, 8, 7, 6, 5])
    with pytest.raises(ValueError):
        env.reset(options={"action_set": [1, 2]})


def test_env_is_deterministic_for_a_seed(train_products):
    def trajectory(seed: int) -> list:
        env = RecommenderEnv(UniformSets(train_products, TRAIN_SET_SIZE))
        obs, info = env.reset(seed=seed)
        env.action_space.seed(seed)
        record = [obs, info["action_set"]]
        for _ in range(200):
            obs, reward, terminated, truncated, _ = env.step(env.action_space.sample())
            record += [obs, reward]
            if terminated or truncated:
                obs, info = env.reset()
                record += [obs, info["action_set"]]
        return record

    first, again, other = trajectory(3), trajectory(3), trajectory(4)
    assert all(np.array_equal(a, b) for a, b in zip(first, again, strict=True))
    assert not np.array_equal(first[0], other[0])


def test_vector_env_is_deterministic_for_a_seed(train_products):
    def rollout(seed: int):
        env = RecommenderVector(64, UniformSets(train_products, TRAIN_SET_SIZE))
        first_obs = env.reset(seed=seed)
        results, _ = run_vector(env, 150, seed=0)
        return first_obs, np.stack([r.obs for r in results]), np.stack([r.reward for r in results]), env.action_sets

    first, again, other = rollout(5), rollout(5), rollout(6)
    for a, b in zip(first, again, strict=True):
        np.testing.assert_array_equal(a, b)
    assert not np.array_equal(first[1], other[1])


def test_vector_env_episodes_end_when_the_user_leaves_or_at_max_steps(train_products):
    max_steps = 40
    env = RecommenderVector(256, UniformSets(train_products, TRAIN_SET_SIZE), max_steps=max_steps)
    env.reset(seed=7)
    results, episodes = run_vector(env, 200, seed=1)
    ends = {"terminated": 0, "truncated": 0}
    for result in results:
        assert not (result.terminated & result.truncated).any()
        finished = {episode.env_index: episode for episode in result.episodes}
        assert set(finished) == set(np.flatnonzero(result.terminated | result.truncated))
        for i, episode in finished.items():
            if result.truncated[i]:
                assert episode.length == max_steps
                ends["truncated"] += 1
            else:
                assert 1 <= episode.length <= max_steps
                ends["terminated"] += 1
    assert ends["terminated"] > 0 and ends["truncated"] > 0
    for episode in episodes:
        assert episode.score == pytest.approx(episode.episode_return / episode.length)
        assert np.isin(episode.action_set, train_products).all()


def test_vector_env_draws_a_new_set_for_each_new_user(train_products):
    env = RecommenderVector(32, UniformSets(train_products, TRAIN_SET_SIZE))
    env.reset(seed=8)
    assert env.action_sets.shape == (32, TRAIN_SET_SIZE)
    rng = np.random.default_rng(2)
    new_sets = 0
    for _ in range(100):
        before = env.action_sets.copy()
        result = env.step(rng.integers(0, TRAIN_SET_SIZE, 32))
        ended = result.terminated | result.truncated
        np.testing.assert_array_equal(env.action_sets[~ended], before[~ended])
        for i in np.flatnonzero(ended):
            assert not np.array_equal(env.action_sets[i], before[i])
            assert len(np.unique(env.action_sets[i])) == TRAIN_SET_SIZE
            new_sets += 1
    assert new_sets > 0


def test_vector_env_observations_are_unit_float32(train_products):
    env = RecommenderVector(16, UniformSets(train_products, TRAIN_SET_SIZE))
    obs = env.reset(seed=9)
    result = env.step(np.zeros(16, dtype=np.int64))
    for observation in (obs, result.obs, result.final_obs):
        assert observation.dtype == np.float32 and observation.shape == (16, 16)
        np.testing.assert_allclose(np.linalg.norm(observation, axis=1), 1.0, rtol=1e-6)
