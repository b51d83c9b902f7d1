"""The CREATE gymnasium envs: the env contract, observations, rewards and the end of an episode."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import actgen.envs  # noqa: F401  (registers the ids)
from actgen.envs.action_sets import FixedSet
from actgen.envs.create.catalog import NO_OP_ID, TOOL_TYPES, tool, tool_type_ids
from actgen.envs.create.env import DEFAULT_SET_SIZE, NO_TOOL, CreateEnv, no_op_first
from actgen.envs.create.game import (
    ALIVE_REWARD,
    BLOCKED_PENALTY,
    GOAL_REWARD,
    PLACED_TOOL_COST,
)
from actgen.envs.create.levels import Level, load_level
from actgen.envs.create.render import luma
from actgen.envs.create.scripted import PushScript, all_tools_set, index_in_all_tools
from actgen.splits import reference_splits

IDS = ["actgen/CreatePush-v0", "actgen/CreateNavigate-v0", "actgen/CreateObstacle-v0", "actgen/CreateSeesaw-v0"]
RAMP = 12  # a flat-ish ramp, 14 px long
NOOP_ACTION = {"index": 0, "position": np.zeros(2, dtype=np.float32)}


def small_level(**fields) -> Level:
    """A level with a target and a goal and whatever else the test needs."""
    values = {"name": "Test", "max_steps": 10, "target": {"position": [0.0, 0.5]}, "goal": {"position": [0.8, -0.8]}, "scenery": []}
    return Level.model_validate({**values, **fields})


def run_no_ops(env, seed=0):
    env.reset(seed=seed)
    rewards = []
    while True:
        _, reward, terminated, truncated, info = env.step(NOOP_ACTION)
        rewards.append(reward)
        if terminated or truncated:
            return rewards, terminated, truncated, info


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("observation", ["image", "state"])
@pytest.mark.filterwarnings("ignore:.*Box observation space m..imum value is .*infinity")  # velocities are unbounded
def test_every_level_passes_the_gymnasium_checker(env_id, observation):
    env = gym.make(env_id, observation=observation, render_mode="rgb_array")
    check_env(env.unwrapped)
    assert env.action_space["index"].n == DEFAULT_SET_SIZE
    env.close()


def test_each_set_has_the_no_op_first_then_distinct_training_tools():
    env = CreateEnv("push")
    train = set(reference_splits("create_gran1").train.tolist())
    sets = [env.reset(seed=seed)[1]["action_set"] for seed in range(20)]
    for action_set in sets:
        assert action_set[0] == NO_OP_ID and len(set(action_set.tolist())) == DEFAULT_SET_SIZE
        assert set(action_set.tolist()) <= train
    assert len({tuple(s) for s in sets}) == len(sets)  # a new set every episode


def test_no_op_first_moves_or_inserts_the_no_op():
    assert no_op_first(np.array([5, 6, NO_OP_ID, 7])).tolist() == [NO_OP_ID, 6, 5, 7]
    assert no_op_first(np.array([5, 6, 8, 7])).tolist() == [NO_OP_ID, 6, 8, 7]


def test_reset_options_choose_the_set_and_are_checked():
    env = CreateEnv("push", action_sampler=FixedSet(np.array([NO_OP_ID, 1, 2])))
    _, info = env.reset(seed=0, options={"action_set": [NO_OP_ID, RAMP, 200]})
    assert info["action_set"].tolist() == [NO_OP_ID, RAMP, 200]
    with pytest.raises(ValueError):
        env.reset(options={"action_set": [RAMP, NO_OP_ID, 200]})


def test_seeded_resets_repeat_and_different_seeds_differ():
    env = CreateEnv("push", observation="state")
    first, _ = env.reset(seed=7)
    again, _ = env.reset(seed=7)
    other, _ = env.reset(seed=8)
    np.testing.assert_array_equal(first, again)
    assert not np.array_equal(first, other)


def test_image_observations_stack_grayscale_frames_of_the_render():
    env = CreateEnv("push", render_mode="rgb_array", frame_stack=3)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (3, 84, 84) and obs.dtype == np.uint8
    assert not obs[:2].any()  # no frames before the first
    rgb = env.render()
    expected = np.vectorize(lambda r, g, b: luma((r, g, b)))(rgb[..., 0], rgb[..., 1], rgb[..., 2])
    np.testing.assert_array_equal(obs[-1], expected)
    first = obs[-1].copy()
    obs, *_ = env.step(NOOP_ACTION)
    np.testing.assert_array_equal(obs[-2], first)
    assert not np.array_equal(obs[-1], first)  # the marker fell


def test_the_state_vector_describes_movers_goal_and_placed_tools():
    env = CreateEnv("push", observation="state", action_sampler=FixedSet(np.array([NO_OP_ID, RAMP])))
    obs, _ = env.reset(seed=0)
    target = env.game.scene.target.body.position
    np.testing.assert_allclose(obs[:2], [target.x / 42 - 1, target.y / 42 - 1], atol=1e-6)
    assert obs.shape == env.observation_space.shape
    obs, *_ = env.step({"index": 1, "position": np.array([-0.5, 0.5], dtype=np.float32)})
    slots, ids = obs[-8 * 4 : -8].reshape(8, 3), obs[-8:]
    assert slots[0, 0] == 1.0 and not slots[1:].any()
    np.testing.assert_allclose(slots[0, 1:3], [-0.5, 0.5])
    np.testing.assert_array_equal(ids, [RAMP] + [NO_TOOL] * 7)


def first_observation_after_placing(tool_id: int) -> np.ndarray:
    env = CreateEnv("push", observation="state", action_sampler=FixedSet(np.array([NO_OP_ID, tool_id])))
    env.reset(seed=0)
    obs, *_ = env.step({"index": 1, "position": np.array([-0.8, 0.9], dtype=np.float32)})
    return obs


def test_a_placed_tool_is_named_by_its_id_never_described_by_its_ground_truth_features():
    # a ramp and a trampoline, placed where nothing reaches them in one step: tools as different
    # as can be, whose observations may differ only in the id
    trampoline = int(np.flatnonzero(tool_type_ids() == TOOL_TYPES.index("Trampoline"))[0])
    ramp_obs, other_obs = first_observation_after_placing(RAMP), first_observation_after_placing(trampoline)
    differs = np.flatnonzero(ramp_obs != other_obs)
    assert list(differs) == [len(ramp_obs) - 8]
    assert (ramp_obs[differs[0]], other_obs[differs[0]]) == (RAMP, trampoline)


def test_a_no_op_step_earns_only_the_alive_reward():
    rewards, terminated, truncated, info = run_no_ops(CreateEnv("push"))
    assert rewards[0] == pytest.approx(ALIVE_REWARD)
    # the marker falls past everything and leaves the screen before touching the target
    assert terminated and not truncated and not info["target_hit"] and info["score"] == 0.0


def test_blocked_placements_are_penalised_and_place_nothing():
    env = CreateEnv("push", action_sampler=FixedSet(np.array([NO_OP_ID, RAMP])))
    env.reset(seed=0)
    target = env.game.scene.target.body.position
    on_target = np.array([target.x / 42 - 1, target.y / 42 - 1], dtype=np.float32)
    _, reward, *_, info = env.step({"index": 1, "position": on_target})
    assert info["blocked"] and not info["placed"] and reward == pytest.approx(ALIVE_REWARD + BLOCKED_PENALTY)
    far = np.array([-0.8, 0.9], dtype=np.float32)
    *_, info = env.step({"index": 1, "position": far})
    assert info["placed"]
    *_, info = env.step({"index": 1, "position": far + np.array([0.29, 0.0], dtype=np.float32)})  # within 0.3 of it
    assert info["blocked"] and len(env.game.placements) == 1


def test_an_episode_is_truncated_at_its_step_limit():
    env = CreateEnv(load_level("push").model_copy(update={"max_steps": 3}))
    rewards, terminated, truncated, info = run_no_ops(env)
    assert len(rewards) == 3 and truncated and not terminated and info["score"] == 0.0


def test_the_target_leaving_the_screen_ends_the_episode():
    rewards, terminated, truncated, _ = run_no_ops(CreateEnv(small_level(max_steps=50)))
    # it falls 1.5 * 42 = 63 px to the bottom: sqrt(63) = 7.9 s, in the 6th step of 1.33 s
    assert terminated and not truncated and len(rewards) == 6


def test_a_scene_that_stops_moving_ends_on_its_second_still_step():
    level = small_level(scenery=[{"kind": "floor", "position": [0.0, 0.4], "length": 16, "thickness": 1}], target={"position": [0.0, 0.5]})
    rewards, terminated, _, _ = run_no_ops(CreateEnv(level))
    assert terminated and len(rewards) == 2  # it settles onto the floor 0.2 px below it in step 1: still after steps 1 and 2


def test_a_subgoal_pays_once_and_leaves():
    level = small_level(
        scenery=[{"kind": "floor", "position": [0.0, 0.0], "length": 16, "thickness": 1}],
        target={"position": [0.0, 0.3]},
        target_subgoals=[[0.0, 4.0 / 42]],  # where the target comes to rest on the floor
        max_steps=8,
    )
    env = CreateEnv(level)
    rewards, *_ = run_no_ops(env)
    assert sum(rewards) == pytest.approx(ALIVE_REWARD * len(rewards) + level.subgoal_reward)
    assert not any(thing.name == "subgoal" for thing in env.game.scene.world.things)


def test_push_rewards_add_up_for_a_scripted_success():
    env = CreateEnv("push", action_sampler=all_tools_set())
    script = PushScript()
    script.reset()
    env.reset(seed=3)
    total, steps = 0.0, 0
    while True:
        spec, position = script.act(env.game)
        _, reward, terminated, truncated, info = env.step({"index": index_in_all_tools(spec), "position": np.asarray(position, np.float32)})
        total, steps = total + reward, steps + 1
        if terminated or truncated:
            break
    assert info["score"] == 1.0
    placed = len(env.game.placements)
    target_reward = load_level("push").target_reward
    assert total == pytest.approx(ALIVE_REWARD * steps + target_reward + GOAL_REWARD - PLACED_TOOL_COST * placed)


def test_tools_resolve_through_the_action_set():
    env = CreateEnv("push", action_sampler=FixedSet(np.array([NO_OP_ID, RAMP])))
    env.reset(seed=0)
    env.step({"index": 1, "position": np.array([-0.8, 0.9], dtype=np.float32)})
    assert env.game.placements[0].tool == tool(RAMP)
