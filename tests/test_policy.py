"""The utility policy (paper Eq. 2): a score per available action from [state; action], equivariant
to the order of the set; the split first layer; the stop logit; the Beta head over parameters in
[-1, 1]; sampling that agrees with the log-probabilities the learner recomputes."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
import torch
from torch import nn

from actgen.config import PolicyConfig
from actgen.envs.spec import ActionHead, EnvSpec
from actgen.errors import UserError
from actgen.policy import build
from actgen.policy.agent import Agent
from actgen.policy.evaluate import SplitEvaluator
from actgen.policy.utility import PolicyOutput, UtilityPolicy, log_prob_and_entropy, sample_actions
from rl_helpers import ground_truth_table, policy_for, policy_tensors, smoke_config

ACTIONS = 30
EMBEDDING_DIM = 5
SET_SIZE = 7
BATCH = 4
CONFIG = PolicyConfig(hidden_dim=16, action_proj_dim=8)
VECTOR_SPACE = gym.spaces.Box(0, 3, shape=(12,), dtype=np.uint8)
IMAGE_SPACE = gym.spaces.Box(0, 255, shape=(2, 20, 20), dtype=np.uint8)


def make_policy(space: gym.spaces.Box = VECTOR_SPACE, param_dim: int = 0, stop_choice: bool = False, seed: int = 0) -> UtilityPolicy:
    """A policy whose heads are redrawn at unit scale (they start near zero, reference §3.2), so
    that its logits and parameter distributions differ clearly between actions and states."""
    policy = UtilityPolicy(space, EMBEDDING_DIM, CONFIG, ActionHead(param_dim=param_dim, stop_choice=stop_choice), seed=seed)
    generator = torch.Generator().manual_seed(seed)
    heads = [policy.action_projection, policy.utility_state, policy.utility_action, policy.utility_out]
    heads += [policy.param_head] if param_dim else []
    heads += [policy.stop_head] if stop_choice else []
    with torch.no_grad():
        for layer in heads:
            nn.init.normal_(layer.weight, std=2 / math.sqrt(layer.in_features), generator=generator)
    return policy.eval()


def inputs(space: gym.spaces.Box = VECTOR_SPACE, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(observations [B, ...], action sets [B, K] of distinct ids, embeddings [A, D])."""
    rng = np.random.default_rng(seed)
    obs = torch.from_numpy(rng.integers(0, int(space.high.max()) + 1, size=(BATCH, *space.shape), dtype=np.uint8))
    sets = torch.from_numpy(np.stack([rng.choice(ACTIONS, SET_SIZE, replace=False) for _ in range(BATCH)]))
    embeddings = torch.from_numpy(rng.normal(size=(ACTIONS, EMBEDDING_DIM)).astype(np.float32))
    return obs, sets, embeddings


@torch.no_grad()
def run(policy: UtilityPolicy, obs: torch.Tensor, sets: torch.Tensor, embeddings: torch.Tensor) -> PolicyOutput:
    return policy(obs, sets, policy.action_keys(embeddings))


@pytest.mark.parametrize("space", [VECTOR_SPACE, IMAGE_SPACE], ids=["vector", "image"])
@pytest.mark.parametrize("stop_choice", [False, True], ids=["no-stop", "stop"])
def test_permuting_the_action_set_permutes_the_logits_and_leaves_the_value(space, stop_choice):
    policy = make_policy(space, stop_choice=stop_choice)
    obs, sets, embeddings = inputs(space)
    base = run(policy, obs, sets, embeddings)
    assert base.logits[:, :SET_SIZE].std() > 0.1, "the logits must differ between actions for the test to mean anything"
    order = torch.from_numpy(np.random.default_rng(1).permutation(SET_SIZE))
    permuted = run(policy, obs, sets[:, order], embeddings)
    torch.testing.assert_close(permuted.logits[:, :SET_SIZE], base.logits[:, order])
    torch.testing.assert_close(permuted.value, base.value)
    if stop_choice:
        torch.testing.assert_close(permuted.logits[:, SET_SIZE], base.logits[:, SET_SIZE])


def test_an_actions_utility_does_not_depend_on_the_rest_of_the_set():
    policy = make_policy()
    obs, sets, embeddings = inputs()
    rng = np.random.default_rng(2)
    others = [rng.choice(np.setdiff1d(np.arange(ACTIONS), row), SET_SIZE - 1, replace=False) for row in sets.numpy()]
    other = torch.cat([sets[:, :1], torch.from_numpy(np.stack(others))], dim=1)
    torch.testing.assert_close(run(policy, obs, other, embeddings).logits[:, 0], run(policy, obs, sets, embeddings).logits[:, 0])


def test_split_first_layer_equals_one_linear_layer_over_state_and_action_concatenated():
    policy = make_policy()
    obs, sets, embeddings = inputs()
    joint = nn.Linear(CONFIG.hidden_dim + CONFIG.action_proj_dim, CONFIG.hidden_dim)
    with torch.no_grad():
        joint.weight.copy_(torch.cat([policy.utility_state.weight, policy.utility_action.weight], dim=1))
        joint.bias.copy_(policy.utility_state.bias)
        state = policy.actor_body(policy.prepare(obs))  # [B, H]
        projected = policy.action_projection(embeddings[sets])  # [B, K, P]
        pairs = torch.cat([state.unsqueeze(1).expand(-1, SET_SIZE, -1), projected], dim=-1)  # [B, K, H + P]
        expected = policy.utility_out(torch.relu(joint(pairs))).squeeze(-1)
    torch.testing.assert_close(run(policy, obs, sets, embeddings).logits, expected)


def test_stop_choice_appends_one_logit_computed_from_the_state():
    policy = make_policy(stop_choice=True)
    obs, sets, embeddings = inputs()
    output = run(policy, obs, sets, embeddings)
    assert output.logits.shape == (BATCH, SET_SIZE + 1)
    with torch.no_grad():
        stop = policy.stop_head(policy.actor_body(policy.prepare(obs))).squeeze(-1)
    torch.testing.assert_close(output.logits[:, -1], stop)
    assert run(make_policy(), obs, sets, embeddings).logits.shape == (BATCH, SET_SIZE)


def test_beta_log_density_maps_unit_interval_to_minus_one_one():
    policy = make_policy(param_dim=2)
    obs, sets, embeddings = inputs()
    with torch.no_grad():
        policy.param_head.weight.zero_()
        policy.param_head.bias.fill_(math.log(math.e - 1))  # alpha = beta = 1 + softplus = 2
    output = run(policy, obs, sets, embeddings)
    torch.testing.assert_close(output.params.concentration1, torch.full((BATCH, 2), 2.0))
    choice = torch.zeros(BATCH, dtype=torch.long)
    params = torch.tensor([[0.0, 0.0], [0.5, -0.5], [0.0, 0.5], [-0.5, 0.0]]).float()
    log_prob, entropy = log_prob_and_entropy(output, choice, params, continuous_entropy_coef=0.1)
    discrete = torch.log_softmax(output.logits, dim=-1)[:, 0]
    # Beta(2, 2) has density 6u(1-u) on [0, 1]; x = 2u - 1 has density 3u(1-u) on [-1, 1].
    unit = (params + 1) / 2
    density = (3 * unit * (1 - unit)).log().sum(-1)
    torch.testing.assert_close(log_prob, discrete + density)
    # Entropy of Beta(a, b) on [0, 1]: ln B(a, b) - (a-1) psi(a) - (b-1) psi(b) + (a+b-2) psi(a+b);
    # for a = b = 2: ln(1/6) - 2 (psi(2) - psi(4)) = ln(1/6) + 2 (1/2 + 1/3).
    beta_entropy = math.log(1 / 6) + 5 / 3
    categorical = -(torch.softmax(output.logits, -1) * torch.log_softmax(output.logits, -1)).sum(-1)
    torch.testing.assert_close(entropy, categorical + 0.1 * 2 * beta_entropy)


@pytest.mark.parametrize("stop_choice", [False, True], ids=["no-stop", "stop"])
def test_sampled_parameters_lie_in_minus_one_one_and_their_log_probability_is_what_the_learner_recomputes(stop_choice):
    policy = make_policy(param_dim=3, stop_choice=stop_choice)
    obs, sets, embeddings = inputs()
    output = run(policy, obs, sets, embeddings)
    rng = np.random.default_rng(0)
    for _ in range(20):
        choice, params, log_prob = sample_actions(output, rng)
        assert params.shape == (BATCH, 3) and params.dtype == np.float32
        assert (params > -1).all() and (params < 1).all()
        assert ((0 <= choice) & (choice < SET_SIZE + stop_choice)).all()
        recomputed, _ = log_prob_and_entropy(output, torch.from_numpy(choice), torch.from_numpy(params), 0.1)
        np.testing.assert_allclose(log_prob, recomputed.numpy(), rtol=1e-5, atol=1e-5)


def test_deterministic_actions_are_the_most_likely_choice_and_the_beta_mean():
    policy = make_policy(param_dim=2)
    obs, sets, embeddings = inputs()
    output = run(policy, obs, sets, embeddings)
    choice, params, _ = sample_actions(output, np.random.default_rng(0), deterministic=True)
    np.testing.assert_array_equal(choice, output.logits.argmax(-1).numpy())
    np.testing.assert_allclose(params, (output.params.mean * 2 - 1).numpy(), rtol=1e-5, atol=1e-6)


def test_sampled_choices_follow_the_softmax():
    probabilities = torch.tensor([0.1, 0.2, 0.3, 0.4], dtype=torch.float64)
    draws = 40_000
    output = PolicyOutput(logits=probabilities.log().float().expand(draws, -1), value=torch.zeros(draws), params=None)
    choice, params, log_prob = sample_actions(output, np.random.default_rng(0))
    frequency = np.bincount(choice, minlength=4) / draws
    # each frequency within 5 standard deviations of its probability
    sigma = np.sqrt(probabilities.numpy() * (1 - probabilities.numpy()) / draws)
    assert (np.abs(frequency - probabilities.numpy()) < 5 * sigma).all()
    np.testing.assert_allclose(log_prob, np.log(probabilities.numpy())[choice], rtol=1e-5)
    assert params.shape == (draws, 0)


def test_sampling_is_reproducible_from_the_callers_generator_alone():
    policy = make_policy(param_dim=1, stop_choice=True)
    output = run(policy, *inputs())
    torch.manual_seed(0)
    first = sample_actions(output, np.random.default_rng(5))
    torch.manual_seed(1)
    second = sample_actions(output, np.random.default_rng(5))
    for a, b in zip(first, second):
        np.testing.assert_array_equal(a, b)


def test_agent_recomputes_its_action_keys_when_new_weights_arrive():
    obs, sets, embeddings = inputs()
    agent = Agent(make_policy(seed=0), embeddings.numpy(), torch.device("cpu"), seed=0, deterministic=True)
    agent.act(obs.numpy(), sets.numpy())
    other = make_policy(seed=1)
    agent.load_weights({name: tensor.numpy() for name, tensor in other.state_dict().items()})
    chosen, _, log_prob = agent.act(obs.numpy(), sets.numpy())
    expected = run(other, obs, sets, embeddings)
    np.testing.assert_array_equal(chosen, expected.logits.argmax(-1).numpy())
    np.testing.assert_allclose(log_prob, torch.log_softmax(expected.logits, -1).max(-1).values.numpy(), atol=1e-5)


def test_policies_with_the_same_seed_start_identical_whatever_the_global_rng():
    torch.manual_seed(0)
    first = UtilityPolicy(VECTOR_SPACE, EMBEDDING_DIM, CONFIG, seed=7).state_dict()
    torch.manual_seed(1)
    second = UtilityPolicy(VECTOR_SPACE, EMBEDDING_DIM, CONFIG, seed=7).state_dict()
    assert first.keys() == second.keys()
    for name in first:
        torch.testing.assert_close(first[name], second[name])


def test_an_evaluation_depends_only_on_its_weights_split_and_episodes():
    """What was evaluated before does not change the next result, so `actgen eval` of a run's
    best version reproduces the figure in its results.json."""
    run = smoke_config()
    table = ground_truth_table(run)
    evaluator = SplitEvaluator(run, table)
    weights = policy_tensors(policy_for(run, table))
    other = policy_tensors(policy_for(run.model_copy(update={"seed": run.seed + 1}), table))
    first = evaluator(weights, "val", 48)
    assert first.episode_return > 0, "the episodes must differ in something for the comparison to mean anything"
    evaluator(other, "val", 48)
    evaluator(weights, "test", 48)
    assert evaluator(weights, "val", 48) == first
    assert SplitEvaluator(run, table)(weights, "val", 48) == first


def test_onehot_encoding_gives_each_element_one_hot_over_the_spaces_codes():
    policy = UtilityPolicy(VECTOR_SPACE, EMBEDDING_DIM, CONFIG.model_copy(update={"observation_encoding": "onehot"}), normalize_observations=False)
    obs = torch.tensor([[0, 1, 2, 3] * 3, [3] * 12], dtype=torch.uint8)
    features = policy.features(obs)
    assert features.shape == (2, 12 * 4)  # codes 0..3 of Box(0, 3)
    expected_first = np.zeros((12, 4))
    expected_first[np.arange(12), [0, 1, 2, 3] * 3] = 1
    np.testing.assert_array_equal(features[0].numpy(), expected_first.ravel())
    np.testing.assert_array_equal(features[1].numpy().reshape(12, 4)[:, 3], np.ones(12))
    assert policy.actor_body.net[0].in_features == 48


def test_onehot_encoding_separates_codes_that_normalised_values_barely_tell_apart():
    """The grid world's lava (9), agent (10) and opening (11) are neighbouring integers; one-hot
    they are orthogonal, each at the same distance from the others."""
    space = gym.spaces.Box(0, 11, shape=(1,), dtype=np.uint8)
    policy = UtilityPolicy(space, EMBEDDING_DIM, CONFIG.model_copy(update={"observation_encoding": "onehot"}), normalize_observations=False)
    lava, agent, opening, empty = policy.features(torch.tensor([[9], [10], [11], [1]], dtype=torch.uint8)).float()
    assert torch.dist(lava, agent) == torch.dist(lava, opening) == torch.dist(lava, empty) == math.sqrt(2)


@pytest.mark.parametrize("space", [IMAGE_SPACE, gym.spaces.Box(-1.0, 1.0, shape=(4,), dtype=np.float32)], ids=["image", "float"])
def test_onehot_encoding_refuses_observations_that_are_not_integer_codes(space):
    with pytest.raises(ValueError, match="one-hot"):
        UtilityPolicy(space, EMBEDDING_DIM, CONFIG.model_copy(update={"observation_encoding": "onehot"}))


def test_a_onehot_encoding_the_envs_observations_cannot_take_is_one_clear_user_error():
    run = smoke_config("policy.observation_encoding=onehot")
    image_env = EnvSpec("images", "success", 10, IMAGE_SPACE, ActionHead(param_dim=2), set_size=5, eval_set_size=5)
    with pytest.raises(UserError, match="observation_encoding=onehot needs observations of integer codes") as caught:
        build.make_policy(run, image_env, EMBEDDING_DIM)
    assert "\n" not in str(caught.value)
