"""The CREATE suite: what actgen's trainer and embedder get from the environment."""

import numpy as np

from actgen.config import load_config
from actgen.envs.action_sets import UniformSets
from actgen.envs.create.catalog import NO_OP_ID, NUM_TOOLS
from actgen.envs.suite import get_suite

SUITE = get_suite("create")


def test_suite_identity_and_splits():
    assert (SUITE.name, SUITE.metric, SUITE.num_actions) == ("create", "success", NUM_TOOLS)
    gran1 = SUITE.splits(load_config("create", "smoke"))
    full_clean = SUITE.splits(load_config("create", "smoke", ["create.split=full_clean"]))
    assert len(gran1.train) == 1098 and len(full_clean.train) == 939
    assert SUITE.ground_truth_features(load_config("create", "smoke")).shape == (NUM_TOOLS, 32)


def test_the_vector_env_steps_placements_and_resets_finished_episodes():
    run = load_config("create", "smoke", ["create.observation=state", "create.level=push"])
    pool = SUITE.splits(run).train
    vector = SUITE.make_vector_env(run, 3, UniformSets(pool[pool != NO_OP_ID], 10))
    obs = vector.reset(seed=0)
    assert obs.shape == (3, *vector.observation_space.shape) and vector.head.param_dim == 2
    assert vector.set_size == 10 and np.all(vector.action_sets[:, 0] == NO_OP_ID)
    rng = np.random.default_rng(0)
    finished = []
    for _ in range(60):
        step = vector.step(rng.integers(0, 10, size=3), rng.uniform(-1, 1, size=(3, 2)).astype(np.float32))
        finished += step.episodes
    assert finished and all(episode.score in (0.0, 1.0) for episode in finished)
    assert all(episode.action_set[0] == NO_OP_ID for episode in finished)


def test_image_observations_reach_the_vector_env_as_uint8_stacks():
    run = load_config("create", "smoke", ["create.level=obstacle", "create.frame_stack=4", "create.observation=image"])
    vector = SUITE.make_vector_env(run, 2, UniformSets(np.arange(100), 5))
    assert vector.reset(seed=1).shape == (2, 4, 84, 84) and vector.observation_space.dtype == np.uint8


def test_state_observations_end_with_the_placed_tools_ids_and_images_name_none():
    state = load_config("create", "smoke", ["create.observation=state", "create.state_tool_slots=5"])
    assert SUITE.spec(state).observed_actions == 5
    assert SUITE.spec(load_config("create", "smoke", ["create.observation=image"])).observed_actions == 0
