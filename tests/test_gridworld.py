"""The grid world: action ids, rewards worked out by hand, the gym env, and the vector env actors step."""

from __future__ import annotations

import itertools

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import actgen.envs  # noqa: F401  (registers actgen/Gridworld-v0)
from actgen.envs.action_sets import UniformSets
from actgen.envs.gridworld.dynamics import (
    AGENT,
    COLOURS,
    EMPTY,
    GOAL,
    GOAL_CODE,
    LAVA,
    MOVES_PER_ACTION,
    NUM_ACTIONS,
    SIZE,
    START,
    SUBGOAL,
    SUBGOAL_REWARD,
    macro_action_id,
    macro_moves,
)
from actgen.envs.gridworld.env import GridworldEnv, GridworldVector
from actgen.envs.gridworld.suite import ground_truth_features

EAST, SOUTH, WEST, NORTH = 0, 1, 2, 3
ONE = np.ones(1, dtype=bool)


def agent_xy(obs: np.ndarray) -> tuple[int, int]:
    """Where the agent is drawn in an observation (flattened x-major)."""
    (index,) = np.flatnonzero(np.asarray(obs) == AGENT)
    return divmod(int(index), SIZE)


def env_with_layout(vertical: bool, river: int, opening: int, **kwargs) -> GridworldEnv:
    env = GridworldEnv(**kwargs)
    env.reset(seed=0)
    env.grid.set_layout(ONE, np.array([vertical]), np.array([river]), np.array([opening]))
    return env


def play(env: GridworldEnv, moves: list[int]) -> list[tuple]:
    """Step `env` with `moves` grouped five at a time into macro-actions: the step tuples."""
    assert len(moves) % MOVES_PER_ACTION == 0
    return [env.step(macro_action_id(moves[k : k + MOVES_PER_ACTION])) for k in range(0, len(moves), MOVES_PER_ACTION)]


# A vertical river at x = 3 open at y = 1: the shortest way to the goal is 6 moves east, then 6 south.
OPEN_NORTH_LAYOUT = dict(vertical=True, river=3, opening=1)
SHORTEST_PATH = [EAST] * 6 + [SOUTH] * 6

WALL_BUMPS = np.array([macro_action_id(np.array(bits) + WEST) for bits in itertools.product((0, 1), repeat=MOVES_PER_ACTION)])
"""The 32 macro-actions made only of west and north moves: from the start they never leave (1, 1)."""


def goal_reward(primitive_steps: int) -> float:
    return 1.0 - 0.9 * primitive_steps / 50


@pytest.mark.parametrize(
    "action_id, moves",
    [
        (0, [EAST] * 5),
        (1, [SOUTH, EAST, EAST, EAST, EAST]),
        (4, [EAST, SOUTH, EAST, EAST, EAST]),
        (3 * 4**4, [EAST, EAST, EAST, EAST, NORTH]),
        (2 + 3 * 4 + 1 * 4**3, [WEST, NORTH, EAST, SOUTH, EAST]),
        (NUM_ACTIONS - 1, [NORTH] * 5),
    ],
)
def test_action_id_maps_to_moves_least_significant_digit_first(action_id, moves):
    assert macro_moves(action_id).tolist() == moves
    assert macro_action_id(moves) == action_id


def test_action_ids_and_move_sequences_are_a_bijection():
    moves = macro_moves(np.arange(NUM_ACTIONS))
    assert moves.shape == (NUM_ACTIONS, MOVES_PER_ACTION)
    assert len(np.unique(moves, axis=0)) == NUM_ACTIONS
    assert [macro_action_id(row) for row in moves] == list(range(NUM_ACTIONS))
    assert macro_moves(np.array([[1, 4]])).shape == (1, 2, MOVES_PER_ACTION)


def test_ground_truth_features_are_total_then_per_move_displacements():
    features = ground_truth_features()
    assert features.shape == (NUM_ACTIONS, 12) and features.dtype == np.float32
    # id 1: south, then four moves east
    assert features[1].tolist() == [4, 1, 0, 1, 1, 0, 1, 0, 1, 0, 1, 0]
    assert features[NUM_ACTIONS - 1].tolist() == [0, -5] + [0, -1] * 5


def test_walls_block_and_the_blocked_move_still_counts_as_a_step():
    env = env_with_layout(**OPEN_NORTH_LAYOUT)
    obs, reward, terminated, truncated, info = env.step(macro_action_id([WEST, NORTH, WEST, NORTH, EAST]))
    assert agent_xy(obs) == (2, 1)
    assert (reward, terminated, truncated) == (0.0, False, False)
    assert env.grid.steps[0] == 5


def test_subgoal_bonus_is_paid_the_first_time_only():
    env = env_with_layout(**OPEN_NORTH_LAYOUT)
    # (2,1), (3,1) the opening, back to (2,1), the opening again, (2,1)
    obs, reward, *_, info = env.step(macro_action_id([EAST, EAST, WEST, EAST, WEST]))
    assert reward == pytest.approx(SUBGOAL_REWARD)
    assert info["subgoal_reached"] and agent_xy(obs) == (2, 1)
    obs, reward, *_ = env.step(macro_action_id([EAST, WEST, EAST, WEST, EAST]))
    assert reward == 0.0 and agent_xy(obs) == (3, 1)
    assert env.grid.codes[0, 3, 1] == SUBGOAL


@pytest.mark.parametrize("wall_bumps", [0, 5, 13])
def test_goal_reward_falls_with_the_primitive_step_count(wall_bumps):
    env = env_with_layout(**OPEN_NORTH_LAYOUT)
    moves = [NORTH] * wall_bumps + SHORTEST_PATH
    moves += [WEST] * (-len(moves) % MOVES_PER_ACTION)  # moves after the goal are never executed
    steps = play(env, moves)
    rewards = [step[1] for step in steps]
    obs, _, terminated, truncated, info = steps[-1]
    assert terminated and not truncated
    assert agent_xy(obs) == GOAL
    assert sum(rewards) == pytest.approx(SUBGOAL_REWARD + goal_reward(wall_bumps + len(SHORTEST_PATH)))
    assert info["score"] == 1.0 and info["success"]
    assert not any(step[2] for step in steps[:-1])


def test_goal_on_the_fiftieth_step_is_a_termination_not_a_truncation():
    env = env_with_layout(**OPEN_NORTH_LAYOUT)
    steps = play(env, [NORTH] * 38 + SHORTEST_PATH)
    assert len(steps) == 10
    _, reward, terminated, truncated, info = steps[-1]
    assert reward == pytest.approx(goal_reward(50))
    assert terminated and not truncated and info["score"] == 1.0


def test_lava_ends_the_episode_with_no_reward_and_skips_the_remaining_moves():
    env = env_with_layout(vertical=False, river=3, opening=7)
    obs, reward, terminated, truncated, info = env.step(macro_action_id([SOUTH, SOUTH, EAST, EAST, EAST]))
    assert (reward, terminated, truncated) == (0.0, True, False)
    assert agent_xy(obs) == (1, 3) and env.grid.codes[0, 1, 3] == LAVA
    assert env.grid.steps[0] == 2
    assert info["score"] == 0.0 and not info["success"]


def test_episode_is_truncated_after_fifty_primitive_steps():
    env = env_with_layout(**OPEN_NORTH_LAYOUT)
    steps = play(env, [NORTH] * 50)
    assert [step[3] for step in steps] == [False] * 9 + [True]
    assert not any(step[2] for step in steps)
    assert steps[-1][4]["score"] == 0.0 and "score" not in steps[-2][4]
    assert agent_xy(steps[-1][0]) == START


def test_time_limit_stops_a_macro_action_part_way():
    env = env_with_layout(**OPEN_NORTH_LAYOUT, max_steps=7)
    play(env, [NORTH] * 5)
    obs, _, terminated, truncated, _ = env.step(macro_action_id([SOUTH] * 5))
    assert agent_xy(obs) == (1, 3) and env.grid.steps[0] == 7
    assert truncated and not terminated


def test_passes_gymnasiums_env_checker():
    env = gym.make("actgen/Gridworld-v0")
    check_env(env.unwrapped, skip_render_check=False)
    assert env.action_space == gym.spaces.Discrete(NUM_ACTIONS)


def test_seeded_reset_is_deterministic_and_covers_every_layout():
    env = gym.make("actgen/Gridworld-v0")
    rivers, openings = set(), set()
    for seed in range(200):
        first, _ = env.reset(seed=seed)
        again, _ = env.reset(seed=seed)
        np.testing.assert_array_equal(first, again)
        codes = first.reshape(SIZE, SIZE)
        (x, y) = np.argwhere(codes == SUBGOAL)[0]
        vertical = bool((codes[x, 1:-1] != EMPTY).all())  # the river fills the opening's column
        rivers.add((vertical, int(x if vertical else y)))
        openings.add(int(y if vertical else x))
        assert agent_xy(first) == START and codes[GOAL] == GOAL_CODE
        assert (codes == LAVA).sum() == SIZE - 3
    assert rivers == {(v, r) for v in (True, False) for r in (3, 4, 5)}
    assert openings == set(range(1, SIZE - 1))


def test_the_action_indexes_the_episodes_action_set():
    env = GridworldEnv(action_sampler=UniformSets(np.arange(NUM_ACTIONS), 3))
    ids = np.array([macro_action_id([EAST] * 5), macro_action_id([SOUTH] * 5), macro_action_id([NORTH] * 5)])
    _, info = env.reset(seed=1, options={"action_set": ids})
    np.testing.assert_array_equal(info["action_set"], ids)
    env.grid.set_layout(ONE, **{name: np.array([value]) for name, value in OPEN_NORTH_LAYOUT.items()})
    obs, *_, info = env.step(1)
    assert agent_xy(obs) == (1, 6)
    np.testing.assert_array_equal(info["action_set"], ids)
    with pytest.raises(ValueError, match="3 ids"):
        env.reset(options={"action_set": ids[:2]})


def test_each_reset_draws_a_new_action_set_from_the_sampler():
    env = GridworldEnv(action_sampler=UniformSets(np.arange(100, 200), 10))
    sets = [env.reset(seed=0 if k == 0 else None)[1]["action_set"] for k in range(20)]
    assert len({tuple(s) for s in sets}) == 20
    assert all(len(set(s)) == 10 and s.min() >= 100 and s.max() < 200 for s in sets)


def moves_towards_the_goal(rng: np.random.Generator, shape: int | tuple[int, ...]) -> np.ndarray:
    """Random macro-actions that move east or south more often than not, so that some reach the goal."""
    moves = rng.choice(4, size=(*np.atleast_1d(shape), MOVES_PER_ACTION), p=[0.4, 0.4, 0.1, 0.1])
    return moves @ 4 ** np.arange(MOVES_PER_ACTION)


def test_gym_env_and_vector_env_agree_step_for_step(all_layouts):
    vertical, river, opening = (np.tile(column, 3) for column in all_layouts)
    count = len(vertical)
    vector = GridworldVector(count)
    vector.reset(seed=0)
    vector.grid.set_layout(np.ones(count, dtype=bool), vertical, river, opening)
    singles = [env_with_layout(*layout) for layout in zip(vertical, river, opening)]
    live = np.ones(count, dtype=bool)
    returns = np.zeros(count)
    outcomes = {"goal": 0, "lava": 0, "truncated": 0}
    rng = np.random.default_rng(7)
    mostly_still = np.arange(count) >= 2 * count // 3  # these envs tend to run out of time
    for step_index in range(10):
        actions = moves_towards_the_goal(rng, count)
        still = mostly_still & (rng.random(count) < 0.8)
        actions[still] = rng.choice(WALL_BUMPS, size=int(still.sum()))
        step = vector.step(actions)
        summaries = {episode.env_index: episode for episode in step.episodes}
        for i in np.flatnonzero(live):
            obs, reward, terminated, truncated, info = singles[i].step(actions[i])
            np.testing.assert_array_equal(step.final_obs[i], obs)
            assert step.reward[i] == pytest.approx(reward)
            assert (step.terminated[i], step.truncated[i]) == (terminated, truncated)
            returns[i] += reward
            assert (i in summaries) == (terminated or truncated)
            if i in summaries:
                summary = summaries[i]
                assert summary.episode_return == pytest.approx(returns[i])
                assert summary.length == step_index + 1 and summary.score == info["score"]
                outcomes["goal" if info["success"] else "truncated" if truncated else "lava"] += 1
                live[i] = False
    assert not live.any()
    assert min(outcomes.values()) > 0, outcomes


def vector_with_layouts(count: int, vertical: bool, river: int, opening: int, **kwargs) -> GridworldVector:
    vector = GridworldVector(count, **kwargs)
    vector.reset(seed=0)
    vector.grid.set_layout(np.ones(count, dtype=bool), *(np.full(count, value) for value in (vertical, river, opening)))
    return vector


def test_vector_autoreset_keeps_the_final_observation_and_starts_a_new_episode():
    vector = vector_with_layouts(2, vertical=False, river=3, opening=7)
    into_lava, stay = macro_action_id([SOUTH, SOUTH, EAST, EAST, EAST]), macro_action_id([NORTH] * 5)
    step = vector.step(np.array([into_lava, stay]))
    assert step.terminated.tolist() == [True, False] and not step.truncated.any()
    assert agent_xy(step.final_obs[0]) == (1, 3)
    assert agent_xy(step.obs[0]) == START
    assert (step.obs[0] == SUBGOAL).sum() == 1 and (step.obs[0] == LAVA).sum() == SIZE - 3
    np.testing.assert_array_equal(step.obs[1], step.final_obs[1])
    [episode] = step.episodes
    assert (episode.env_index, episode.episode_return, episode.length, episode.score) == (0, 0.0, 1, 0.0)
    assert vector.lengths.tolist() == [0, 1]


def test_vector_episode_summary_of_a_success():
    vector = vector_with_layouts(1, **OPEN_NORTH_LAYOUT)
    moves = SHORTEST_PATH + [WEST] * 3
    rewards = []
    for k in range(0, len(moves), MOVES_PER_ACTION):
        step = vector.step(np.array([macro_action_id(moves[k : k + MOVES_PER_ACTION])]))
        rewards.append(float(step.reward[0]))
    assert rewards == pytest.approx([SUBGOAL_REWARD, 0.0, goal_reward(12)])
    [episode] = step.episodes
    assert episode.episode_return == pytest.approx(SUBGOAL_REWARD + goal_reward(12))
    assert (episode.length, episode.score) == (3, 1.0)
    assert vector.returns[0] == 0.0


def test_vector_draws_a_new_action_set_for_each_new_episode():
    vector = GridworldVector(4, UniformSets(WALL_BUMPS, 8))
    vector.reset(seed=3)
    first_sets = vector.action_sets.copy()
    assert all(set(row) <= set(WALL_BUMPS) and len(set(row)) == 8 for row in first_sets)
    for _ in range(9):
        step = vector.step(np.zeros(4, dtype=np.int64))
        assert not step.episodes
        np.testing.assert_array_equal(vector.action_sets, first_sets)
    step = vector.step(np.zeros(4, dtype=np.int64))
    assert step.truncated.all() and not step.terminated.any()
    assert [episode.length for episode in step.episodes] == [10] * 4
    for episode in step.episodes:
        np.testing.assert_array_equal(episode.action_set, first_sets[episode.env_index])
        assert not np.array_equal(vector.action_sets[episode.env_index], first_sets[episode.env_index])


def test_vector_envs_are_independent_of_each_other(all_layouts):
    """Other actions in env 0 change nothing in the other envs' first episodes."""
    count = len(all_layouts[0])
    rng = np.random.default_rng(11)
    actions = moves_towards_the_goal(rng, (6, count))
    changed = actions.copy()
    changed[:, 0] = macro_action_id([NORTH] * 5)
    runs = []
    for plan in (actions, changed):
        vector = GridworldVector(count)
        vector.reset(seed=0)
        vector.grid.set_layout(np.ones(count, dtype=bool), *all_layouts)
        runs.append([vector.step(row) for row in plan])
    first_episode = np.ones(count, dtype=bool)
    first_episode[0] = False
    for original, other in zip(*runs):
        for field in ("final_obs", "reward", "terminated", "truncated"):
            np.testing.assert_array_equal(getattr(original, field)[first_episode], getattr(other, field)[first_episode])
        first_episode &= ~(original.terminated | original.truncated)
    assert [agent_xy(step.final_obs[0]) for step in runs[1]] == [START] * 6
    assert agent_xy(runs[0][0].final_obs[0]) != START


def test_vector_reset_is_seeded_and_rejects_choices_outside_the_set():
    sampler = UniformSets(np.arange(NUM_ACTIONS), 50)
    one, two = GridworldVector(8, sampler), GridworldVector(8, sampler)
    np.testing.assert_array_equal(one.reset(seed=5), two.reset(seed=5))
    np.testing.assert_array_equal(one.action_sets, two.action_sets)
    with pytest.raises(ValueError):
        one.step(np.full(8, 50))
    with pytest.raises(ValueError):
        one.step(np.zeros(7, dtype=np.int64))


def test_render_draws_the_grid_north_up():
    env = env_with_layout(vertical=False, river=3, opening=7, render_mode="rgb_array")
    image = env.render()
    cell = image.shape[0] // SIZE
    assert image.shape == (SIZE * cell, SIZE * cell, 3) and image.dtype == np.uint8

    def colour_at(x: int, y: int) -> tuple[int, ...]:
        return tuple(image[y * cell, x * cell])  # rows are y, columns x

    assert colour_at(*START) == COLOURS[AGENT] and colour_at(*GOAL) == COLOURS[GOAL_CODE]
    assert colour_at(1, 3) == COLOURS[LAVA] and colour_at(3, 1) == COLOURS[EMPTY]
    assert colour_at(7, 3) == COLOURS[SUBGOAL]
