"""`EnvSuite.spec`: what the policy sees and emits, known without building an env, and equal to what the env does."""

import numpy as np
import pytest

from actgen.config import load_config
from actgen.envs.action_sets import UniformSets, training_sampler
from actgen.envs.create.env import CreateEnv, state_vector
from actgen.envs.create.levels import LEVELS
from actgen.envs.registry import ENVS
from actgen.envs.spec import ActionHead
from actgen.envs.suite import get_suite
from actgen.errors import UserError

VARIANTS = [
    ("gridworld", []),
    ("recommender", []),
    ("create", ["create.observation=state"]),
    ("create", ["create.observation=image", "create.frame_stack=2"]),
    ("stacking", ["stacking.observation=state"]),
    ("stacking", ["stacking.observation=image"]),
]


@pytest.mark.parametrize(("env", "overrides"), VARIANTS, ids=[f"{env}-{'-'.join(o) or 'default'}" for env, o in VARIANTS])
def test_the_spec_describes_the_env_the_suite_builds(env, overrides):
    run = load_config(env, "smoke", overrides)
    suite = get_suite(env)
    spec = suite.spec(run)
    vector = suite.make_vector_env(run, 1, UniformSets(suite.splits(run).train, run.sampling.set_size))
    try:
        obs = vector.reset(seed=0)
        assert spec.observation_space == vector.observation_space
        assert obs.shape[1:] == spec.observation_space.shape and obs.dtype == spec.observation_space.dtype
        assert spec.head == vector.head
        assert (spec.name, spec.metric, spec.num_actions) == (env, suite.metric, suite.num_actions)
        assert (spec.set_size, spec.eval_set_size) == (run.sampling.set_size, run.sampling.eval_set_size) == (vector.set_size, run.sampling.eval_set_size)
    finally:
        vector.close()


@pytest.mark.parametrize(("env", "overrides"), VARIANTS[:3], ids=[env for env, _ in VARIANTS[:3]])
def test_under_fixed_sampling_the_spec_trains_with_the_whole_training_split(env, overrides):
    run = load_config(env, "smoke", [*overrides, "sampling.mode=fixed"])
    suite = get_suite(env)
    train = suite.splits(run).train
    sampler = training_sampler(run.sampling, train, np.zeros(len(train), dtype=np.int64))
    vector = suite.make_vector_env(run, 1, sampler)
    try:
        vector.reset(seed=0)
        assert suite.spec(run).set_size == vector.set_size == len(train) != run.sampling.set_size
    finally:
        vector.close()


def test_a_fixed_set_smaller_than_the_split_is_the_size_asked_for_and_a_larger_one_is_refused():
    run = load_config("recommender", "smoke", ["sampling.mode=fixed", "sampling.fixed_set_size=2000"])
    suite = get_suite("recommender")
    train = suite.splits(run).train
    sampler = training_sampler(run.sampling, train, np.zeros(len(train), dtype=np.int64))
    assert suite.spec(run).set_size == sampler.set_size == 2000 < len(train)
    with pytest.raises(UserError, match="fixed_set_size = 5001 is more than the 5000 training actions"):
        suite.check(load_config("recommender", "smoke", ["sampling.mode=fixed", "sampling.fixed_set_size=5001"]))


def test_the_action_heads_say_what_each_env_decides():
    heads = {name: get_suite(name).head for name in ENVS}
    assert heads["gridworld"] == heads["recommender"] == ActionHead()
    assert (heads["create"].param_dim, heads["create"].stop_choice) == (2, False)
    assert (heads["stacking"].param_dim, heads["stacking"].stop_choice) == (1, True)
    assert heads["stacking"].choices(20) == 21 and heads["create"].choices(50) == 50


def test_an_action_head_refuses_what_cannot_be():
    with pytest.raises(ValueError):
        ActionHead(param_dim=1, param_low=1.0, param_high=-1.0)
    with pytest.raises(ValueError):
        ActionHead(params_may_depend_on_choice=True)


@pytest.mark.parametrize("level", LEVELS)
def test_the_create_state_size_is_the_length_of_the_state_vector_in_every_level(level):
    env = CreateEnv(level, observation="state", state_tool_slots=3)
    env.reset(seed=0)
    assert env.observation_space.shape == (len(state_vector(env.game, 3)),)


@pytest.mark.parametrize(("env", "overrides", "missing"), [
    ("recommender", ["embedding.method=hvae"], "recommender has no learned action embedder"),
    ("create", ["create.embedding_input=video", "create.dataset.video_resolution=3"], "too small for the video embedder"),
    ("create", ["create.embedding_input=video", "embedding.samples_per_action=3"], "exceeds the 2 samples per action"),
    ("stacking", ["embedding.samples_per_action=5"], "exceeds the 4 samples per action"),
    ("stacking", ["embedding.batch_actions=500"], "exceeds the 405 training actions"),
])
def test_a_run_an_env_cannot_do_is_refused_in_one_line_before_any_work(env, overrides, missing, tmp_path):
    run = load_config(env, "smoke", overrides)
    with pytest.raises(UserError, match=missing) as caught:
        get_suite(env).check(run)
    assert "\n" not in str(caught.value)


@pytest.mark.parametrize("env", ENVS)
@pytest.mark.parametrize("preset", ["smoke", "local", "paper"])
def test_every_preset_passes_its_envs_check(env, preset):
    get_suite(env).check(load_config(env, preset))
