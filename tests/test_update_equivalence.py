"""The PPO update of actgen/ppo/update.py (observations prepared once per update, the utility
head's [B, K, hidden] tensor made a cache-sized block at a time) against the plain one of
actgen/ppo/reference.py on a fixed batch of real grid-world rollouts: the same losses and
gradients, bit for bit on one thread (what the learner runs on) and to float tolerance on two; a
whole update the same bit for bit with the same optimizer, and close to it with the learner's
fused Adam. The blocked head alone against finite differences and the formula it computes."""

from __future__ import annotations

import contextlib
import copy
import dataclasses
from collections.abc import Callable

import numpy as np
import pytest
import torch

from actgen.policy import utility
from actgen.policy.utility import SetUtilities, rows_per_block, set_utilities
from actgen.ppo.learner import PPOLearner
from actgen.ppo.reference import PLAIN, plain_optimizer, plain_prepare
from actgen.ppo.update import PREPARED_ONCE, Batch, UpdatePath, make_optimizer, ppo_terms, ppo_update
from rl_helpers import Actor, ground_truth_table, policy_for, smoke_config


ADAM_ROUNDING = 1e-4
"""A difference in a weight this small a fraction of Adam's largest move is rounding (the bias of a
utility output whose gradients are near zero differed by 1.1% of its 1.1e-5 move, 1e-5 of lr x
steps, on one CPU and less on another)."""


@pytest.fixture(scope="module")
def run():
    return smoke_config("ppo.rollout_steps=32")


@pytest.fixture(scope="module")
def trained(run) -> tuple[PPOLearner, Batch]:
    """A learner after one update (so that the observation normaliser holds statistics) and a
    batch of fresh rollouts of both actors."""
    table = ground_truth_table(run)
    learner = PPOLearner(policy_for(run, table), torch.from_numpy(np.array(table.vectors)), run, torch.device("cpu"))
    actors = [Actor(run, table, f"actor-{index}", seed=index) for index in range(2)]
    for actor in actors:
        learner.offer(actor.collect()[0])
    learner.update()
    rollouts = []
    for actor in actors:
        actor.agent.load_weights(learner.weights())
        rollouts.append(actor.collect(learner.version)[0])
    return learner, learner._batch(rollouts)


@contextlib.contextmanager
def torch_threads(count: int):
    before = torch.get_num_threads()
    torch.set_num_threads(count)
    try:
        yield count
    finally:
        torch.set_num_threads(before)


@pytest.fixture(params=[1, 2], ids=["1-thread", "2-threads"])
def threads(request):
    with torch_threads(request.param) as count:
        yield count


def losses_and_gradients(learner: PPOLearner, batch: Batch, path: UpdatePath) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
    """The loss terms of `path` on the batch's first half, and the gradients of its loss."""
    policy = copy.deepcopy(learner.policy)
    index = torch.arange(len(batch) // 2)
    minibatch = batch.subset(index)
    inputs = path.prepare(policy, batch.obs)[index]
    output = path.forward(policy, inputs, minibatch.action_sets, policy.action_keys(learner.embeddings))
    terms = ppo_terms(output, minibatch, learner.config, learner.run.policy.param_entropy_coef)
    terms["loss"].backward()
    return {name: value.detach() for name, value in terms.items()}, {name: p.grad for name, p in policy.named_parameters()}


def assert_same(first: dict[str, torch.Tensor], second: dict[str, torch.Tensor], exact: bool) -> None:
    assert first.keys() == second.keys()
    for name in first:
        if exact:
            assert torch.equal(first[name], second[name]), name
        else:
            torch.testing.assert_close(first[name], second[name], rtol=1e-5, atol=1e-7, msg=name)


def test_the_batch_exercises_the_utility_head(trained):
    learner, batch = trained
    assert learner.policy.onehot_codes and learner.policy.normalize_observations
    assert batch.action_sets.shape[1] == learner.run.sampling.set_size
    assert float(learner.policy.obs_norm.var.min()) != 1.0
    half_batch = len(batch) // 2
    assert rows_per_block(half_batch, batch.action_sets.shape[1], learner.run.policy.hidden_dim, torch.device("cpu")) < half_batch


def test_losses_and_gradients_match_the_plain_update(trained, threads):
    learner, batch = trained
    plain_terms, plain_gradients = losses_and_gradients(learner, batch, PLAIN)
    terms, gradients = losses_and_gradients(learner, batch, PREPARED_ONCE)
    assert all(gradient is not None and gradient.abs().sum() > 0 for gradient in gradients.values())
    assert_same(plain_terms, terms, exact=threads == 1)
    assert_same(plain_gradients, gradients, exact=threads == 1)


def whole_update(learner: PPOLearner, batch: Batch, path: UpdatePath, make: Callable) -> tuple[dict[str, float], dict[str, torch.Tensor]]:
    """The statistics and the weights after one update of `learner`'s policy by `path`, with the optimizer `make` builds."""
    policy = copy.deepcopy(learner.policy)
    with torch_threads(1):
        stats = ppo_update(policy, learner.embeddings, make(policy, learner.config), dataclasses.replace(batch), learner.config,
                           learner.run.policy.param_entropy_coef, torch.Generator().manual_seed(0), path)
    return stats, policy.state_dict()


def test_a_whole_update_on_one_thread_is_bit_identical_to_the_plain_one_with_the_same_optimizer(trained):
    learner, batch = trained
    plain_stats, plain_weights = whole_update(learner, batch, PLAIN, plain_optimizer)
    stats, weights = whole_update(learner, batch, PREPARED_ONCE, plain_optimizer)
    assert stats == plain_stats
    assert_same(plain_weights, weights, exact=True)


def test_the_learners_update_with_fused_adam_reaches_the_plain_updates_weights(trained):
    """Fused Adam rounds differently, and Adam's step divides by the root of each gradient's
    running square, so where a gradient is near zero a rounding difference grows: the weights
    agree to within 1% of how far the update moved each tensor, or, for a tensor that barely
    moved, within ADAM_ROUNDING of the furthest Adam can move a weight (about lr a step), not bit
    for bit."""
    learner, batch = trained
    steps = learner.config.epochs * learner.config.minibatches
    rounding = ADAM_ROUNDING * learner.config.lr * steps
    plain_stats, plain_weights = whole_update(learner, batch, PLAIN, plain_optimizer)
    stats, weights = whole_update(learner, batch, PREPARED_ONCE, make_optimizer)
    assert stats.keys() == plain_stats.keys()
    for name, value in plain_stats.items():
        assert stats[name] == pytest.approx(value, rel=1e-4, abs=1e-6), name
    before = learner.policy.state_dict()
    for name, _ in learner.policy.named_parameters():
        moved = float((plain_weights[name] - before[name]).abs().max())
        assert moved > 0, name
        assert float((weights[name] - plain_weights[name]).abs().max()) <= max(0.01 * moved, rounding), name


def test_one_hot_codes_are_prepared_to_the_same_bits_as_the_normalised_one_hot_batch(trained):
    learner, batch = trained
    prepared = learner.policy.prepare(batch.obs)
    assert torch.equal(prepared, plain_prepare(learner.policy, batch.obs))
    assert len(torch.unique(prepared)) > 2  # normalised, not raw 0 and 1


@pytest.fixture
def small_blocks(monkeypatch):
    """Blocks of 2 rows for sets of 3 actions of width 5 (the last block of 7 rows holds 1)."""
    monkeypatch.setattr(utility, "HIDDEN_BLOCK_ELEMENTS", 2 * 3 * 5)
    monkeypatch.setattr(utility, "BLOCK_PAIRS_MULTIPLE", 1)


def head_inputs(dtype: torch.dtype) -> tuple[torch.Tensor, ...]:
    """States' parts [7, 5], a table of 4 action keys (so that sets repeat actions), sets [7, 3],
    the output layer's weight [1, 5] and bias [1]."""
    generator = torch.Generator().manual_seed(3)
    state_part = torch.randn(7, 5, generator=generator, dtype=dtype, requires_grad=True)
    keys = torch.randn(4, 5, generator=generator, dtype=dtype, requires_grad=True)
    action_sets = torch.randint(4, (7, 3), generator=generator)
    weight = torch.randn(1, 5, generator=generator, dtype=dtype, requires_grad=True)
    bias = torch.randn(1, generator=generator, dtype=dtype, requires_grad=True)
    return state_part, keys, action_sets, weight, bias


def test_the_blocked_utility_heads_gradients_are_the_derivatives_of_its_values(small_blocks):
    assert rows_per_block(7, 3, 5, torch.device("cpu")) == 2
    assert torch.autograd.gradcheck(SetUtilities.apply, head_inputs(torch.float64))


def test_the_blocked_utility_head_is_the_papers_formula(small_blocks):
    """w · ReLU(W_s h(s) + W_a P c) + b for every (state, action) pair, its gradients those of
    the formula written out by advanced indexing."""
    state_part, keys, action_sets, weight, bias = head_inputs(torch.float32)
    output_layer = torch.nn.Linear(5, 1)
    with torch.no_grad():
        output_layer.weight.copy_(weight)
        output_layer.bias.copy_(bias)
    upstream = torch.randn(7, 3, generator=torch.Generator().manual_seed(4))
    leaves = (state_part, keys, output_layer.weight, output_layer.bias)

    def values_and_gradients(head: Callable[[], torch.Tensor]) -> tuple[torch.Tensor, list[torch.Tensor]]:
        utilities = head()
        gradients = torch.autograd.grad((utilities * upstream).sum(), leaves)
        return utilities.detach(), list(gradients)

    formula = values_and_gradients(lambda: (torch.relu(state_part.unsqueeze(1) + keys[action_sets]) @ output_layer.weight.t() + output_layer.bias).squeeze(-1))
    blocked = values_and_gradients(lambda: set_utilities(state_part, keys, action_sets, output_layer))
    torch.testing.assert_close(blocked[0], formula[0])
    for mine, expected in zip(blocked[1], formula[1]):
        torch.testing.assert_close(mine, expected)
