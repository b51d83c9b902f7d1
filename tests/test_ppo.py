"""PPO's pieces against numbers computed by hand: GAE with terminations and truncations, the clipped
surrogate, the clipped value loss, the entropy bonus and their weighted sum, advantage
normalisation, the learning-rate schedule and gradient-norm clipping."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
import torch

from actgen.config import PolicyConfig, PPOConfig
from actgen.policy.utility import UtilityPolicy
from actgen.ppo.gae import advantages, next_values
from actgen.ppo.update import Batch, linear_lr, ppo_losses, ppo_update

GAMMA, LAM = 0.9, 0.8
SET_SIZE = 4
EMBEDDING_DIM = 3
STATE_VALUE = 0.3
"""The critic of `flat_policy` says this in every state."""


def test_gae_stops_at_a_termination_and_bootstraps_a_truncation_from_its_own_observation():
    # One env, four steps: step 1 terminates, step 2 is truncated (the observation it reached is
    # worth 5), step 3 continues into the next rollout (the last observation is worth 7).
    reward = np.array([[1.0], [2.0], [3.0], [4.0]], dtype=np.float32)
    value = np.array([[0.5], [1.0], [1.5], [2.0]], dtype=np.float32)
    terminated = np.array([[False], [True], [False], [False]])
    truncated = np.array([[False], [False], [True], [False]])
    reached = next_values(value, np.array([7.0]), truncated, np.array([5.0]))
    np.testing.assert_allclose(reached[:, 0], [1.0, 1.5, 5.0, 7.0])

    result = advantages(reward, value, reached, terminated, truncated, GAMMA, LAM)
    a3 = 4 + GAMMA * 7 - 2.0  # 8.3: bootstrapped from the last observation
    a2 = 3 + GAMMA * 5 - 1.5  # 6.0: bootstrapped from the truncated observation, not from step 3
    a1 = 2 - 1.0  # 1.0: terminated, nothing to bootstrap
    a0 = (1 + GAMMA * 1.0 - 0.5) + GAMMA * LAM * a1  # 2.12: continues into step 1 only
    np.testing.assert_allclose(result[:, 0], [a0, a1, a2, a3], rtol=1e-6)
    assert result.dtype == np.float32


def test_truncated_values_fill_the_truncated_steps_in_row_major_order():
    value = np.zeros((3, 2))
    truncated = np.array([[False, True], [False, False], [True, True]])
    reached = next_values(value, np.array([8.0, 9.0]), truncated, np.array([1.0, 2.0, 3.0]))
    np.testing.assert_array_equal(reached, [[0.0, 1.0], [0.0, 0.0], [2.0, 3.0]])


def test_gae_of_two_envs_is_each_env_alone():
    rng = np.random.default_rng(0)
    reward, value, reached = (rng.normal(size=(5, 2)) for _ in range(3))
    terminated = np.array([[0, 0], [1, 0], [0, 0], [0, 1], [0, 0]], dtype=bool)
    truncated = np.array([[0, 1], [0, 0], [0, 0], [0, 0], [1, 0]], dtype=bool)
    both = advantages(reward, value, reached, terminated, truncated, GAMMA, LAM)
    for env in range(2):
        column = slice(env, env + 1)
        alone = advantages(reward[:, column], value[:, column], reached[:, column], terminated[:, column], truncated[:, column], GAMMA, LAM)
        np.testing.assert_allclose(both[:, column], alone)


def test_gae_with_lambda_one_and_no_ends_is_the_discounted_return_minus_the_value():
    reward = np.array([[1.0], [0.0], [2.0]])
    value = np.array([[0.25], [0.5], [0.75]])
    reached = next_values(value, np.array([4.0]), np.zeros((3, 1), bool), np.zeros(0))
    result = advantages(reward, value, reached, np.zeros((3, 1), bool), np.zeros((3, 1), bool), GAMMA, 1.0)
    returns = [1 + GAMMA * 0 + GAMMA**2 * 2 + GAMMA**3 * 4, 0 + GAMMA * 2 + GAMMA**2 * 4, 2 + GAMMA * 4]
    np.testing.assert_allclose(result[:, 0], np.array(returns) - value[:, 0], rtol=1e-6)


def flat_policy() -> UtilityPolicy:
    """A utility policy whose logits are all equal (uniform over any set) and whose critic says
    STATE_VALUE everywhere, so that every loss term can be worked out by hand."""
    space = gym.spaces.Box(0.0, 1.0, shape=(2,), dtype=np.float32)
    policy = UtilityPolicy(space, EMBEDDING_DIM, PolicyConfig(hidden_dim=8, action_proj_dim=4), normalize_observations=False)
    with torch.no_grad():
        policy.utility_out.weight.zero_()
        policy.utility_out.bias.fill_(0.7)
        policy.critic_head.weight.zero_()
        policy.critic_head.bias.fill_(STATE_VALUE)
    return policy


def hand_batch(ratios: list[float], advantage: list[float], old_values: list[float], returns: list[float]) -> Batch:
    """A batch for `flat_policy` whose new/old probability ratios are `ratios`."""
    count = len(ratios)
    uniform_logp = -math.log(SET_SIZE)
    return Batch(
        obs=torch.rand(count, 2, generator=torch.Generator().manual_seed(1)),
        action_sets=torch.arange(count * SET_SIZE).reshape(count, SET_SIZE) % 6,
        choice=torch.tensor([0, 1, 2, 3])[:count],
        params=torch.zeros(count, 0),
        logp=torch.tensor([uniform_logp - math.log(r) for r in ratios]),
        advantages=torch.tensor(advantage),
        returns=torch.tensor(returns),
        values=torch.tensor(old_values),
    )


EMBEDDINGS = torch.randn(6, EMBEDDING_DIM, generator=torch.Generator().manual_seed(0))
RATIOS = [0.5, 1.05, 1.5, 0.5]
ADVANTAGES = [1.0, -2.0, 3.0, -2.0]
V = STATE_VALUE
OLD_VALUES = [V - 0.5, V - 0.05, V + 0.5, V - 0.5]
RETURNS = [V + 1.0, V - 2.0, V + 1.0, V - 1.0]
CONFIG = PPOConfig(clip=0.1, value_clip=0.1, value_coef=0.5, entropy_coef=0.05)


def scalar(tensor: torch.Tensor) -> float:
    return float(tensor.detach())


def test_ppo_loss_terms_match_hand_computed_values():
    terms = ppo_losses(flat_policy(), EMBEDDINGS, hand_batch(RATIOS, ADVANTAGES, OLD_VALUES, RETURNS), CONFIG, 0.1)
    # Clipped surrogate, per sample max(-A r, -A clip(r, 0.9, 1.1)):
    #   r=0.5, A=1: max(-0.5, -0.9) = -0.5   (a fall in probability of a good action is not clipped)
    #   r=1.05, A=-2: 2.1                     (inside the clip range)
    #   r=1.5, A=3: max(-4.5, -3.3) = -3.3   (no credit beyond 1 + clip)
    #   r=0.5, A=-2: max(1.0, 1.8) = 1.8      (the pessimistic bound)
    assert scalar(terms["policy_loss"]) == pytest.approx((-0.5 + 2.1 - 3.3 + 1.8) / 4, abs=1e-6)
    # Clipped value loss, 0.5 * mean max((V - R)^2, (V_clipped - R)^2), V = 0.3 everywhere:
    #   V_old = V - 0.5 -> clipped V - 0.4; R = V + 1: max(1, 1.96) = 1.96
    #   V_old = V - 0.05 -> V itself;       R = V - 2: 4
    #   V_old = V + 0.5 -> V + 0.4;          R = V + 1: max(1, 0.36) = 1
    #   V_old = V - 0.5 -> V - 0.4;          R = V - 1: max(1, 0.36) = 1
    assert scalar(terms["value_loss"]) == pytest.approx(0.5 * (1.96 + 4 + 1 + 1) / 4, abs=1e-5)
    # Uniform over four actions.
    assert scalar(terms["entropy"]) == pytest.approx(math.log(SET_SIZE), abs=1e-6)
    expected = (0.1 / 4) + 0.5 * (0.5 * 7.96 / 4) - 0.05 * math.log(SET_SIZE)
    assert scalar(terms["loss"]) == pytest.approx(expected, abs=1e-5)
    assert scalar(terms["clip_fraction"]) == pytest.approx(3 / 4)
    kl = np.mean([(r - 1) - math.log(r) for r in RATIOS])
    assert scalar(terms["approx_kl"]) == pytest.approx(kl, abs=1e-6)


def test_ppo_loss_weights_follow_the_config():
    batch = hand_batch(RATIOS, ADVANTAGES, OLD_VALUES, RETURNS)
    base = ppo_losses(flat_policy(), EMBEDDINGS, batch, CONFIG, 0.1)
    heavier = CONFIG.model_copy(update={"value_coef": 2.0, "entropy_coef": 0.5})
    terms = ppo_losses(flat_policy(), EMBEDDINGS, batch, heavier, 0.1)
    expected = scalar(base["policy_loss"]) + 2.0 * scalar(base["value_loss"]) - 0.5 * scalar(base["entropy"])
    assert scalar(terms["loss"]) == pytest.approx(expected, abs=1e-6)


def test_loss_gradient_flows_only_through_the_new_policy():
    policy = flat_policy()
    terms = ppo_losses(policy, EMBEDDINGS, hand_batch(RATIOS, ADVANTAGES, OLD_VALUES, RETURNS), CONFIG, 0.1)
    terms["loss"].backward()
    assert policy.utility_out.weight.grad is not None and policy.critic_head.bias.grad is not None
    # The critic's bias moves the value of every sample; only unclipped terms pull on it:
    # d/dV 0.5 * mean(...) over the samples where the unclipped error is the larger one
    # (samples 2, 3, 4: errors V - R = 2, -1, 1), times value_coef.
    assert float(policy.critic_head.bias.grad) == pytest.approx(0.5 * (2 - 1 + 1) / 4, abs=1e-5)


def test_advantages_are_normalised_before_the_update():
    batch = hand_batch(RATIOS, [1.0, 2.0, 3.0, 4.0], OLD_VALUES, RETURNS)
    policy = flat_policy()
    config = CONFIG.model_copy(update={"epochs": 1, "minibatches": 1})
    ppo_update(policy, EMBEDDINGS, torch.optim.SGD(policy.parameters(), lr=0.0), batch, config, 0.1, torch.Generator().manual_seed(0))
    # mean 2.5, unbiased standard deviation sqrt(5/3)
    np.testing.assert_allclose(batch.advantages.numpy(), (np.array([1, 2, 3, 4]) - 2.5) / math.sqrt(5 / 3), rtol=1e-5)

    raw = hand_batch(RATIOS, [1.0, 2.0, 3.0, 4.0], OLD_VALUES, RETURNS)
    ppo_update(policy, EMBEDDINGS, torch.optim.SGD(policy.parameters(), lr=0.0), raw, config.model_copy(update={"normalize_advantages": False}),
               0.1, torch.Generator().manual_seed(0))
    np.testing.assert_array_equal(raw.advantages.numpy(), [1, 2, 3, 4])


def test_learning_rate_decays_linearly_to_its_final_fraction_and_stays_there():
    config = PPOConfig(lr=1e-3, lr_final_fraction=0.1, lr_env_steps=1000)
    assert linear_lr(config, 0) == pytest.approx(1e-3)
    assert linear_lr(config, 500) == pytest.approx(1e-3 * (1 - 0.9 * 0.5))
    assert linear_lr(config, 1000) == pytest.approx(1e-4)
    assert linear_lr(config, 5000) == pytest.approx(1e-4)


def parameter_step(max_grad_norm: float) -> tuple[float, float]:
    """(norm of the parameter change, norm of the raw gradient) of one plain-SGD step with lr 1."""
    policy = UtilityPolicy(gym.spaces.Box(0.0, 1.0, shape=(2,), dtype=np.float32), EMBEDDING_DIM, PolicyConfig(hidden_dim=8, action_proj_dim=4),
                           normalize_observations=False, seed=3)
    batch = hand_batch(RATIOS, ADVANTAGES, OLD_VALUES, RETURNS)
    config = CONFIG.model_copy(update={"epochs": 1, "minibatches": 1, "max_grad_norm": max_grad_norm, "normalize_advantages": False})
    before = torch.cat([p.detach().flatten().clone() for p in policy.parameters()])
    terms = ppo_losses(policy, EMBEDDINGS, batch, config, 0.1)
    raw = torch.autograd.grad(terms["loss"], list(policy.parameters()), allow_unused=True)
    raw_norm = float(torch.sqrt(sum((g**2).sum() for g in raw if g is not None)))
    ppo_update(policy, EMBEDDINGS, torch.optim.SGD(policy.parameters(), lr=1.0), batch, config, 0.1, torch.Generator().manual_seed(0))
    after = torch.cat([p.detach().flatten() for p in policy.parameters()])
    return float((after - before).norm()), raw_norm


def test_gradient_norm_is_clipped_to_max_grad_norm():
    step, raw_norm = parameter_step(max_grad_norm=1e-3)
    assert raw_norm > 1e-2
    assert step == pytest.approx(1e-3, rel=1e-3)


def test_a_minibatch_with_a_non_finite_loss_is_skipped_and_counted_and_the_others_step():
    policy = flat_policy()
    config = CONFIG.model_copy(update={"epochs": 1, "minibatches": 2, "normalize_advantages": False})
    before = [p.detach().clone() for p in policy.parameters()]
    poisoned = hand_batch(RATIOS, [1.0, -2.0, 3.0, math.inf], OLD_VALUES, RETURNS)
    stats = ppo_update(policy, EMBEDDINGS, torch.optim.SGD(policy.parameters(), lr=0.1), poisoned, config, 0.1, torch.Generator().manual_seed(0))
    assert stats["skipped_minibatches"] == 1.0
    assert all(math.isfinite(value) for value in stats.values())
    assert all(torch.isfinite(p).all() for p in policy.parameters())
    assert any(not torch.equal(a, b) for a, b in zip(before, policy.parameters()))
    stepped = [p.detach().clone() for p in policy.parameters()]
    everything = hand_batch(RATIOS, [math.nan] * 4, OLD_VALUES, RETURNS)
    stats = ppo_update(policy, EMBEDDINGS, torch.optim.SGD(policy.parameters(), lr=0.1), everything, config, 0.1, torch.Generator().manual_seed(0))
    assert stats["skipped_minibatches"] == 2.0 and "loss" not in stats
    assert all(torch.equal(a, b) for a, b in zip(stepped, policy.parameters()))


def test_a_gradient_within_max_grad_norm_is_left_alone():
    step, raw_norm = parameter_step(max_grad_norm=1e6)
    assert step == pytest.approx(raw_norm, rel=1e-4)
