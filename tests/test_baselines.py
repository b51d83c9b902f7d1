"""The baselines, each one setting away: random embeddings; the nearest-neighbour policy (a Gaussian
point, the nearest *available* action, the point's log-density for PPO); the distance-based
policy (minus squared distances as utilities); a PPO update for every policy kind; and the
default utility policy unchanged by the heads added beside it."""

from __future__ import annotations

import hashlib
import math

import gymnasium as gym
import numpy as np
import pytest
import torch
from torch import nn

from actgen.bus import schemas
from actgen.bus.codec import Context, decode, encode
from actgen.config import PolicyConfig
from actgen.embedding.pipeline import build_embeddings, random_embeddings
from actgen.envs.gridworld.suite import SUITE
from actgen.envs.spec import ActionHead
from actgen.policy.baselines import (
    POINT_BOX, POINT_INITIAL_STD, STD_FLOOR, DistancePolicy, NearestNeighbourPolicy, PointOutput, bounded_point, log_prob_and_entropy,
    nearest_choice, sample_actions,
)
from actgen.policy.build import make_policy
from actgen.policy.evaluate import SplitEvaluator
from actgen.policy.utility import UtilityPolicy
from actgen.ppo.learner import PPOLearner
from rl_helpers import Actor, ground_truth_table, policy_for, smoke_config
from test_policy import CONFIG, EMBEDDING_DIM, VECTOR_SPACE, inputs
from test_policy import make_policy as make_test_utility_policy

EMBEDDINGS = torch.tensor([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [3.0, 3.0], [-2.0, 0.0]])
"""Five actions in a plane; the largest coordinate is 3, so the point's box is [-6, 6]²."""
BOX = POINT_BOX * 3.0
POINT = (0.9, 0.2)
"""Nearest to action 1, which the set below leaves out; of the set, nearest to action 2."""
SET = torch.tensor([[2, 3, 4]])
SPACE = gym.spaces.Box(0, 3, shape=(4,), dtype=np.uint8)
SMALL = PolicyConfig(hidden_dim=8)
STD = 0.5


def logit(p: float) -> float:
    return math.log(p / (1 - p))


def head_outputs(point: tuple[float, ...], std: float) -> list[float]:
    """The nearest-neighbour head's outputs for a Gaussian of mean `point` and standard deviation
    `std` in every dimension, in the box of `EMBEDDINGS`: the inverse of `bounded_point` by hand."""
    width = BOX - STD_FLOOR
    shift = logit((POINT_INITIAL_STD - STD_FLOOR) / width)
    return [BOX * math.atanh(p / BOX) for p in point] + [logit((std - STD_FLOOR) / width) - shift] * len(point)


def pointing(policy: NearestNeighbourPolicy | DistancePolicy, point: tuple[float, ...], std: float = STD) -> None:
    """Make the policy output `point` (and, for the nearest-neighbour policy, standard deviation
    `std` in every dimension) whatever the state."""
    outputs = head_outputs(point, std) if isinstance(policy, NearestNeighbourPolicy) else list(point)
    with torch.no_grad():
        policy.point_head.weight.zero_()
        policy.point_head.bias.copy_(torch.tensor(outputs))


def nearest_policy(head: ActionHead = ActionHead(), point: tuple[float, ...] = POINT, config: PolicyConfig = SMALL) -> NearestNeighbourPolicy:
    policy = NearestNeighbourPolicy(SPACE, 2, config, head, normalize_observations=False, seed=0).eval()
    pointing(policy, point)
    return policy


def observations(count: int = 1) -> torch.Tensor:
    return torch.zeros((count, *SPACE.shape), dtype=torch.uint8)


def test_nearest_neighbour_takes_the_nearest_available_action_not_a_nearer_unavailable_one():
    assert int(nearest_choice(torch.tensor([POINT]), EMBEDDINGS[SET])) == 0
    assert int(nearest_choice(torch.tensor([POINT]), EMBEDDINGS[torch.tensor([[4, 3, 1, 2]])])) == 2
    policy = nearest_policy()
    output = policy(observations(), SET, policy.action_keys(EMBEDDINGS))
    choice, params, _ = sample_actions(output, np.random.default_rng(0), deterministic=True)
    assert SET[0, choice[0]] == 2
    np.testing.assert_allclose(params, [np.array(POINT) / BOX], rtol=1e-6)


def test_a_drawn_point_takes_its_own_nearest_available_action():
    policy = nearest_policy()
    output = policy(observations(64), SET.expand(64, -1), policy.action_keys(EMBEDDINGS))
    choice, params, _ = sample_actions(output, np.random.default_rng(1))
    points = params * BOX
    by_hand = [min(range(3), key=lambda k: float(((EMBEDDINGS[SET[0, k]] - torch.tensor(p)) ** 2).sum())) for p in points]
    np.testing.assert_array_equal(choice, by_hand)
    assert len(set(choice.tolist())) > 1


@pytest.mark.parametrize("reduction, dimensions_counted", [("mean", 1), ("sum", 2)])
def test_nearest_neighbour_log_probability_and_entropy_are_the_gaussian_points_by_hand(reduction, dimensions_counted):
    policy = nearest_policy(config=PolicyConfig(hidden_dim=8, point_entropy=reduction))
    output = policy(observations(), SET, policy.action_keys(EMBEDDINGS))
    np.testing.assert_allclose(output.point.loc.detach().numpy(), [POINT], rtol=1e-5)
    np.testing.assert_allclose(output.point.scale.detach().numpy(), [[STD, STD]], rtol=1e-5)
    drawn = np.array([POINT[0] + STD, POINT[1] - STD])  # one standard deviation off in each dimension
    params = torch.tensor(drawn[None] / BOX, dtype=torch.float32)
    with torch.no_grad():
        log_prob, entropy = log_prob_and_entropy(output, torch.tensor([0]), params, continuous_entropy_coef=0.1)
    one_dimension = -0.5 - math.log(STD) - 0.5 * math.log(2 * math.pi)
    assert float(log_prob) == pytest.approx(2 * one_dimension, abs=1e-5), "the log-density is always the whole point's"
    one_entropy = 0.5 * math.log(2 * math.pi * math.e) + math.log(STD)
    assert float(entropy) == pytest.approx(dimensions_counted * one_entropy, abs=1e-5)


def test_the_point_gaussian_stays_within_its_box_whatever_the_head_outputs():
    box = torch.tensor(BOX)
    outputs = torch.tensor([[-1e4, 0.0, 1e4], [0.0, 0.0, 0.0]])
    point = bounded_point(outputs[:1], torch.tensor([[-1e4, 0.0, 1e4]]), box)
    np.testing.assert_allclose(point.loc.numpy(), [[-BOX, 0.0, BOX]], rtol=1e-6)
    np.testing.assert_allclose(point.scale.numpy(), [[STD_FLOOR, POINT_INITIAL_STD, BOX]], rtol=1e-5)
    assert float(bounded_point(outputs[1:], outputs[1:], box).loc.abs().max()) == 0.0
    largest_entropy = 0.5 * math.log(2 * math.pi * math.e) + math.log(BOX)
    assert float(point.entropy().max()) == pytest.approx(largest_entropy, rel=1e-5), "the entropy bonus cannot widen it past the box"
    narrow = bounded_point(torch.zeros(1, 1), torch.zeros(1, 1), torch.tensor(0.4))
    assert float(narrow.scale) == pytest.approx(0.2, rel=1e-5), "a box narrower than twice the initial spread starts at half its width"


@pytest.mark.parametrize("head", [ActionHead(), ActionHead(param_dim=2, stop_choice=True)], ids=["plain", "params-and-stop"])
def test_the_recorded_log_probability_is_the_one_the_update_recomputes(head):
    policy = nearest_policy(head, point=(0.5, 0.5))
    sets = torch.tensor([[0, 1, 2, 3]] * 32)
    output = policy(observations(32), sets, policy.action_keys(EMBEDDINGS))
    choice, params, logp = sample_actions(output, np.random.default_rng(2))
    assert params.shape == (32, head.param_dim + 2) and np.abs(params).max() <= 1.0
    recomputed, _ = log_prob_and_entropy(output, torch.as_tensor(choice), torch.as_tensor(params), 0.1)
    np.testing.assert_allclose(logp, recomputed.detach().numpy(), rtol=1e-5, atol=1e-5)
    if head.stop_choice:
        stops = choice == 4
        assert 0 < stops.sum() < 32, "the stop choice starts at 1 in K + 1 = 5"


def test_distance_based_utilities_are_minus_the_squared_distances_by_hand():
    policy = DistancePolicy(SPACE, 2, SMALL, normalize_observations=False, seed=0)
    pointing(policy, POINT)
    sets = torch.tensor([[1, 2, 3]])
    logits = policy(observations(), sets, policy.action_keys(EMBEDDINGS)).logits
    np.testing.assert_allclose(logits.detach().numpy(), [[-(0.1**2 + 0.2**2), -(0.9**2 + 0.8**2), -(2.1**2 + 2.8**2)]], rtol=1e-6)


def test_random_embeddings_are_seeded_gaussians_of_the_configured_size(tmp_path):
    first = random_embeddings(1024, 16, seed=3)
    assert first.shape == (1024, 16) and first.dtype == np.float32
    np.testing.assert_array_equal(first, random_embeddings(1024, 16, seed=3))
    assert not np.array_equal(first, random_embeddings(1024, 16, seed=4))
    assert abs(float(first.mean())) < 0.05 and float(first.std()) == pytest.approx(1.0, abs=0.05)
    run = smoke_config("embedding.method=random", "embedding.action_dim=6")
    table = build_embeddings(run, SUITE, tmp_path, progress=False)
    assert (table.method, table.dim, len(table.vectors)) == ("random", 6, SUITE.num_actions)
    np.testing.assert_array_equal(table.vectors, random_embeddings(SUITE.num_actions, 6, run.seed))


@pytest.fixture(scope="module")
def table():
    return ground_truth_table(smoke_config())


@pytest.mark.parametrize("kind, policy_class", [("utility", UtilityPolicy), ("nearest", NearestNeighbourPolicy), ("distance", DistancePolicy)])
def test_a_ppo_update_runs_for_every_policy_kind(kind, policy_class, table):
    run = smoke_config(f"policy.kind={kind}", "ppo.epochs=1", "ppo.minibatches=1", "ppo.rollout_steps=16", "actor.envs_per_actor=4")
    policy = policy_for(run, table)
    assert isinstance(policy, policy_class) and run.method == f"ground-truth-{kind}"
    learner = PPOLearner(policy, torch.from_numpy(np.array(table.vectors)), run, torch.device("cpu"))
    before = {name: tensor.copy() for name, tensor in learner.weights().items()}
    rollout, _ = Actor(run, table).collect()
    assert rollout.params.shape == (16, 4, policy.param_width)
    body = decode(encode(schemas.ROLLOUT, {**rollout.to_body(), "incarnation": "i"}), schemas.ROLLOUT, Context(param_dim=policy.param_width))
    learner.offer(rollout.from_body(body))
    stats = learner.update().stats
    assert learner.version == 1 and all(math.isfinite(value) for value in stats.values())
    assert stats["approx_kl"] == pytest.approx(0.0, abs=1e-3), "the recorded log-probabilities are the policy's own"
    assert any(not np.array_equal(before[name], tensor) for name, tensor in learner.weights().items())


def test_nearest_neighbour_evaluation_takes_actions_of_the_evaluated_split_only(table):
    run = smoke_config("policy.kind=nearest", "evaluator.envs=2")
    evaluator = SplitEvaluator(run, table)
    env = evaluator.make_env("test", 2)
    obs = env.reset(0)
    choice, _, _ = evaluator.agent.act(obs, env.action_sets)
    chosen = env.action_sets[np.arange(2), choice]
    assert set(chosen.tolist()) <= set(table.splits.test.tolist())
    result = evaluator(evaluator.policy_tensors(), "test", 4)
    assert result.episodes == 4 and 0.0 <= result.score <= 1.0


Fingerprint = tuple[str, int, float, float]


def fingerprint(tensors: dict[str, torch.Tensor] | list[tuple[str, torch.Tensor]]) -> Fingerprint:
    """Named tensors as (a digest of their names in order, elements, sum, dot product with fixed
    Gaussian weights): a change to any name or element shows, while the rounding by which one
    CPU's kernels differ from another's (the QR of the orthogonal init) does not, as it would in
    a digest of the exact bytes."""
    items = list(tensors.items() if isinstance(tensors, dict) else tensors)
    names = hashlib.sha256("\n".join(name for name, _ in items).encode()).hexdigest()[:16]
    flat = np.concatenate([tensor.detach().double().reshape(-1).numpy() for _, tensor in items])
    weights = np.random.default_rng(0).standard_normal(flat.size)
    return names, flat.size, float(flat.sum()), float(flat @ weights)


def same_fingerprint(actual: Fingerprint, recorded: Fingerprint) -> bool:
    return actual[:2] == recorded[:2] and actual[2:] == pytest.approx(recorded[2:], rel=1e-5, abs=1e-6)


def test_the_default_utility_policy_is_unchanged_by_the_heads_added_beside_it(table):
    """Fingerprints of code whose exact bytes matched digests recorded before the baselines were
    added (on the CI machine of 2026-12-18; a new machine's CPU rounds the orthogonal init's QR
    differently): the same parameters, created in the same order from the same generator, and
    the same outputs."""
    heads = UtilityPolicy(VECTOR_SPACE, EMBEDDING_DIM, CONFIG, ActionHead(param_dim=2, stop_choice=True), seed=3)
    assert same_fingerprint(fingerprint(heads.state_dict()), ("0db3413d1a05ba4f", 1552, 15.713115718334045, -13.764958727111583))
    run = smoke_config()
    policy = make_policy(run, SUITE.spec(run), table.dim)
    assert same_fingerprint(fingerprint(policy.state_dict()), ("bbf04f0c9d8e3118", 144027, 980.2049453874135, -17.877108595763822))
    policy = make_test_utility_policy(param_dim=2, stop_choice=True, seed=3)
    obs, sets, embeddings = inputs()
    with torch.no_grad():
        output = policy(obs, sets, policy.action_keys(embeddings))
    outputs = [("logits", output.logits), ("value", output.value), ("a", output.params.concentration1), ("b", output.params.concentration0)]
    assert same_fingerprint(fingerprint(outputs), ("3592b2457164c19b", 52, 121.23340474069118, 6.279342665282296))


def test_point_policies_share_the_encoders_and_critic_of_the_utility_policy():
    utility = UtilityPolicy(VECTOR_SPACE, EMBEDDING_DIM, CONFIG, seed=5)
    for policy in (NearestNeighbourPolicy(VECTOR_SPACE, EMBEDDING_DIM, CONFIG, seed=5), DistancePolicy(VECTOR_SPACE, EMBEDDING_DIM, CONFIG, seed=5)):
        shared = {name: tensor for name, tensor in policy.state_dict().items() if not name.startswith("point_head")}
        assert all(torch.equal(tensor, utility.state_dict()[name]) for name, tensor in shared.items())
        assert isinstance(policy.point_head, nn.Linear)
    output = NearestNeighbourPolicy(VECTOR_SPACE, EMBEDDING_DIM, CONFIG, seed=5)(*inputs()[:2], inputs()[2])
    assert isinstance(output, PointOutput) and output.point.loc.shape == (len(output.value), EMBEDDING_DIM)
