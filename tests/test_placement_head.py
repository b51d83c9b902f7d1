"""What CREATE's policy sees and emits: the placement head's log-probability and entropy by hand
(given the state, and given the state and the chosen tool), observations that name placed tools
only through their embeddings, and the image trunk the actor and the critic share."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
import torch

from actgen.config import PolicyConfig, load_config
from actgen.envs.action_sets import FixedSet
from actgen.envs.create.catalog import NO_OP_ID, TOOL_TYPES, NUM_TOOLS, tool_type_ids
from actgen.envs.create.env import CreateEnv
from actgen.envs.spec import ActionHead
from actgen.envs.suite import get_suite
from actgen.errors import UserError
from actgen.policy.build import make_policy
from actgen.policy.utility import UtilityPolicy, log_prob_and_entropy, sample_actions

ACTIONS, EMBEDDING_DIM, SET_SIZE, BATCH, FEATURES = 12, 3, 5, 6, 4
CONFIG = PolicyConfig(hidden_dim=8, action_proj_dim=4)
PLACEMENT = ActionHead(param_dim=2, params_may_depend_on_choice=True)
IMAGES = gym.spaces.Box(0, 255, (3, 84, 84), np.uint8)


def vector_space(observed_actions: int = 0) -> gym.spaces.Box:
    return gym.spaces.Box(-np.inf, np.inf, (FEATURES + observed_actions,), np.float32)


def beta_log_density(a: torch.Tensor, b: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    """log of u^(a-1) (1-u)^(b-1) / B(a, b), written out."""
    log_beta_function = torch.lgamma(a) + torch.lgamma(b) - torch.lgamma(a + b)
    return (a - 1) * u.log() + (b - 1) * (1 - u).log() - log_beta_function


def beta_entropy(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """ln B(a, b) - (a-1) ψ(a) - (b-1) ψ(b) + (a+b-2) ψ(a+b)."""
    log_beta_function = torch.lgamma(a) + torch.lgamma(b) - torch.lgamma(a + b)
    return log_beta_function - (a - 1) * torch.digamma(a) - (b - 1) * torch.digamma(b) + (a + b - 2) * torch.digamma(a + b)


def batch(seed: int = 0) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    rng = np.random.default_rng(seed)
    obs = torch.from_numpy(rng.normal(size=(BATCH, FEATURES)).astype(np.float32))
    sets = torch.from_numpy(np.stack([rng.choice(ACTIONS, SET_SIZE, replace=False) for _ in range(BATCH)]))
    embeddings = torch.from_numpy(rng.normal(size=(ACTIONS, EMBEDDING_DIM)).astype(np.float32))
    return obs, sets, embeddings


def tool_dependent_policy() -> UtilityPolicy:
    policy = UtilityPolicy(vector_space(), EMBEDDING_DIM, CONFIG.model_copy(update={"params_given_choice": True}), PLACEMENT, normalize_observations=False)
    with torch.no_grad():  # at unit scale, so that the tool moves the Beta clearly
        torch.nn.init.normal_(policy.param_head.weight, std=1.0, generator=torch.Generator().manual_seed(1))
    return policy.eval()


@torch.no_grad()
def test_the_placement_given_the_tool_has_the_log_probability_and_entropy_written_out():
    policy = tool_dependent_policy()
    obs, sets, embeddings = batch()
    output = policy(obs, sets, policy.action_keys(embeddings))
    assert output.params is None
    choice = torch.tensor([0, 1, 2, 3, 4, 0])
    params = torch.tensor([[0.0, 0.5], [-0.3, 0.9], [0.7, -0.7], [0.1, 0.2], [-0.9, 0.0], [0.4, 0.4]])
    log_prob, entropy = log_prob_and_entropy(output, choice, params, continuous_entropy_coef=0.1)
    # by hand: alpha, beta = 1 + softplus(W [h(s); tanh(T c_tool)] + b) for the tool chosen
    state = policy.actor_body(obs)
    tool = torch.tanh(policy.param_tool[0](embeddings[sets[torch.arange(BATCH), choice]]))
    alpha, beta = (1 + torch.nn.functional.softplus(policy.param_head(torch.cat([state, tool], 1)))).chunk(2, -1)
    unit = (params + 1) / 2
    discrete = torch.log_softmax(output.logits, -1)[torch.arange(BATCH), choice]
    torch.testing.assert_close(log_prob, discrete + (beta_log_density(alpha, beta, unit) - math.log(2)).sum(-1))
    categorical = -(torch.softmax(output.logits, -1) * torch.log_softmax(output.logits, -1)).sum(-1)
    torch.testing.assert_close(entropy, categorical + 0.1 * beta_entropy(alpha, beta).sum(-1))


@torch.no_grad()
def test_the_placement_given_the_tool_changes_with_the_tool_and_is_drawn_after_it():
    policy = tool_dependent_policy()
    obs, sets, embeddings = batch()
    output = policy(obs, sets, policy.action_keys(embeddings))
    first, second = output.param_distribution(torch.zeros(BATCH, dtype=torch.long)), output.param_distribution(torch.ones(BATCH, dtype=torch.long))
    assert not torch.allclose(first.concentration1, second.concentration1)
    rng = np.random.default_rng(0)
    for _ in range(10):
        choice, params, log_prob = sample_actions(output, rng)
        recomputed, _ = log_prob_and_entropy(output, torch.from_numpy(choice), torch.from_numpy(params), 0.1)
        np.testing.assert_allclose(log_prob, recomputed.numpy(), rtol=1e-5, atol=1e-5)
    # the deterministic placement is the Beta mean of the deterministic tool
    choice, params, _ = sample_actions(output, rng, deterministic=True)
    mean = output.param_distribution(torch.from_numpy(choice)).mean * 2 - 1
    np.testing.assert_allclose(params, mean.numpy(), rtol=1e-5, atol=1e-6)


def test_a_placement_given_the_tool_needs_an_env_and_policy_that_allow_it():
    with pytest.raises(ValueError):
        UtilityPolicy(vector_space(), EMBEDDING_DIM, CONFIG.model_copy(update={"params_given_choice": True}), ActionHead(param_dim=1))
    run = load_config("create", "smoke", ["policy.params_given_choice=true", "policy.kind=nearest"])
    with pytest.raises(UserError):
        make_policy(run, get_suite("create").spec(run), EMBEDDING_DIM)


@torch.no_grad()
def test_observed_action_ids_become_their_embeddings_after_the_rest_is_normalised():
    policy = UtilityPolicy(vector_space(2), EMBEDDING_DIM, CONFIG, PLACEMENT, observed_actions=2)
    _, _, embeddings = batch()
    policy.use_action_embeddings(embeddings)
    policy.obs_norm.update(torch.tensor([[0.0, 0, 0, 0], [2.0, 4, 6, 8]]))  # mean (1, 2, 3, 4), std (1, 2, 3, 4)
    obs = torch.tensor([[2.0, 4, 6, 8, 7, -1], [0.0, 0, 0, 0, -1, 11]])
    prepared = policy.prepare(obs)
    assert policy.obs_norm.mean.shape == (FEATURES,)
    torch.testing.assert_close(prepared[:, :FEATURES], torch.tensor([[1.0] * 4, [-1.0] * 4]), atol=1e-6, rtol=0)
    zeros = torch.zeros(EMBEDDING_DIM)
    torch.testing.assert_close(prepared[0, FEATURES:], torch.cat([embeddings[7], zeros]))
    torch.testing.assert_close(prepared[1, FEATURES:], torch.cat([zeros, embeddings[11]]))
    assert policy.actor_body.net[0].in_features == FEATURES + 2 * EMBEDDING_DIM


def test_the_embeddings_an_observation_is_read_with_are_not_weights():
    policy = UtilityPolicy(vector_space(2), EMBEDDING_DIM, CONFIG, PLACEMENT, observed_actions=2)
    with pytest.raises(RuntimeError):
        policy.prepare(torch.zeros(1, FEATURES + 2))
    policy.use_action_embeddings(batch()[2])
    assert not any("action_embeddings" in name for name in policy.state_dict())


@torch.no_grad()
def test_two_create_tools_with_different_parameters_and_one_embedding_look_the_same_to_the_policy():
    # a ramp and a trampoline placed where nothing reaches them in one step: their ground-truth
    # features differ, and with the same embedding the policy's input must not
    ramp = int(np.flatnonzero(tool_type_ids() == TOOL_TYPES.index("Ramp"))[0])
    trampoline = int(np.flatnonzero(tool_type_ids() == TOOL_TYPES.index("Trampoline"))[0])
    run = load_config("create", "smoke", ["create.observation=state"])
    spec = get_suite("create").spec(run)
    embeddings = torch.from_numpy(np.random.default_rng(0).normal(size=(NUM_TOOLS, 16)).astype(np.float32))
    embeddings[trampoline] = embeddings[ramp]
    policy = make_policy(run, spec, 16)
    policy.use_action_embeddings(embeddings)
    observations = []
    for tool_id in (ramp, trampoline):
        env = CreateEnv("push", observation="state", action_sampler=FixedSet(np.array([NO_OP_ID, tool_id])))
        env.reset(seed=0)
        obs, *_ = env.step({"index": 1, "position": np.array([-0.8, 0.9], dtype=np.float32)})
        observations.append(torch.from_numpy(obs[None]))
    assert not torch.equal(*observations)  # the ids differ
    torch.testing.assert_close(policy.prepare(observations[0]), policy.prepare(observations[1]), rtol=0, atol=0)


def image_policy(trunk: str) -> UtilityPolicy:
    return UtilityPolicy(IMAGES, EMBEDDING_DIM, CONFIG.model_copy(update={"image_trunk": trunk}), PLACEMENT).eval()


def test_image_observations_go_through_one_trunk_the_actor_and_the_critic_share():
    shared, separate = image_policy("shared"), image_policy("separate")
    conv = sum(p.numel() for p in shared.actor_body.parameters())
    assert sum(p.numel() for p in separate.parameters()) - sum(p.numel() for p in shared.parameters()) == conv
    obs = torch.from_numpy(np.random.default_rng(0).integers(0, 256, (2, 3, 84, 84), dtype=np.uint8))
    with torch.no_grad():
        before = shared.value(obs)
        shared.actor_body.out[0].bias.add_(1.0)  # the actor's trunk moves the critic's value
        assert not torch.allclose(before, shared.value(obs))
        _, sets, embeddings = batch()
        output = shared(obs, sets[:2], shared.action_keys(embeddings))
        torch.testing.assert_close(output.value, shared.value(obs))
