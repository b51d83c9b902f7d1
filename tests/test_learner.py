"""The learner's algorithm without the bus: stale rollouts dropped and counted, the behaviour
log-probabilities in the ratio, bootstrapping at episode ends, a batch independent of arrival
order (what sync mode relies on), and checkpoints that resume exactly or are refused."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from actgen.errors import UserError
from actgen.policy.utility import log_prob_and_entropy
from actgen.ppo.learner import PPOLearner, load_checkpoint_state
from actgen.ppo.rollout import Rollout
from actgen.ppo.update import linear_lr
from actgen.runs import RunDir
from rl_helpers import Actor, ground_truth_table, policy_for, policy_tensors, smoke_config

CPU = torch.device("cpu")


@pytest.fixture(scope="module")
def run():
    return smoke_config("ppo.epochs=1", "ppo.minibatches=2", "ppo.rollout_steps=32", "actor.envs_per_actor=4")


@pytest.fixture(scope="module")
def table(run):
    return ground_truth_table(run)


def new_learner(run, table) -> PPOLearner:
    return PPOLearner(policy_for(run, table), torch.from_numpy(np.array(table.vectors)), run, CPU)


def follow(actor: Actor, learner: PPOLearner) -> None:
    """Give the actor the learner's current weights."""
    actor.agent.load_weights(learner.weights())


def assert_same_weights(first: dict[str, np.ndarray], second: dict[str, np.ndarray]) -> None:
    assert first.keys() == second.keys()
    for name in first:
        np.testing.assert_array_equal(first[name], second[name], err_msg=name)


def test_rollouts_older_than_the_maximum_lag_are_dropped_and_counted(run, table):
    assert run.learner.max_policy_lag == 2
    learner = new_learner(run, table)
    actor = Actor(run, table)
    old = {}
    late = Actor(run, table, "actor-late", seed=1)
    for version in range(4):
        rollout, _ = actor.collect(version=learner.version)
        old[version], _ = late.collect(version=learner.version)  # kept back, to arrive late (in its own order)
        assert learner.offer(rollout)
        learner.update()
        follow(actor, learner)
    assert learner.version == 4
    assert not learner.offer(old[0]) and not learner.offer(old[1])  # lags 4 and 3
    assert learner.offer(old[2]) and learner.offer(old[3])  # lags 2 and 1
    assert learner.dropped == {"stale": 2}
    report = learner.update()
    assert report.lags == [2, 1] and report.rollouts == 2 and report.actors == [old[2].actor, old[3].actor]


def test_rollouts_left_waiting_are_dropped_once_they_grow_too_stale(run, table):
    """An update takes a fixed number of rollouts; those left for later updates must still be
    within the maximum lag when they are trained on, or be dropped and counted."""
    learner = new_learner(run, table)
    actor = Actor(run, table)
    for _ in range(8):
        assert learner.offer(actor.collect(version=0)[0])
    lags = []
    while len(learner.pending) >= 2:
        lags += learner.update(2).lags
    assert lags == [0, 0, 1, 1, 2, 2]
    assert learner.dropped == {"stale": 2} and learner.pending == []


def test_a_rollout_sent_again_is_trained_on_once(run, table):
    """An actor resends its last rollout while the learner stays at its version (it may have been
    lost): a copy that arrives before or after the update that took it is dropped and counted,
    while another rollout of the same actor, version and sequence number with other samples is not."""
    learner = new_learner(run, table)
    rollout = Actor(run, table, "actor-0", seed=0).collect()[0]
    twin = Actor(run, table, "actor-0", seed=1).collect()[0]
    assert (twin.actor, twin.sequence, twin.version) == (rollout.actor, rollout.sequence, rollout.version)
    copy = Rollout.from_body(rollout.to_body())
    assert learner.offer(rollout) and not learner.offer(copy)
    assert learner.offer(twin)
    report = learner.update()
    assert report.rollouts == 2
    assert not learner.offer(Rollout.from_body(rollout.to_body()))  # lag 1: not stale, already taken
    assert learner.dropped == {"duplicate": 2} and learner.pending == []


def test_rollouts_that_never_arrived_are_counted_as_lost_from_the_gaps_in_an_actors_sequence(run, table):
    learner = new_learner(run, table)
    actor, other = Actor(run, table, "actor-0", seed=0), Actor(run, table, "actor-1", seed=1)
    sent = [actor.collect()[0] for _ in range(4)]
    for rollout in (sent[0], other.collect()[0], sent[3]):  # actor-0's 1 and 2 went nowhere
        learner.offer(rollout)
    assert learner.dropped == {"lost": 2}
    restarted = Actor(run, table, "actor-0", seed=2)  # numbers its rollouts from 0 again (other samples: not copies)
    for rollout in (restarted.collect()[0], restarted.collect()[0], other.collect()[0]):
        learner.offer(rollout)
    assert learner.dropped == {"lost": 2} and len(learner.pending) == 6


def test_updates_count_versions_and_environment_steps(run, table):
    learner = new_learner(run, table)
    first, second = Actor(run, table, "actor-0", seed=0), Actor(run, table, "actor-1", seed=1)
    for rollout in (first.collect()[0], second.collect()[0]):
        learner.offer(rollout)
    steps = 2 * run.ppo.rollout_steps * run.actor.envs_per_actor
    assert learner.pending_env_steps() == steps
    report = learner.update()
    assert (report.version, report.env_steps, report.batch_env_steps, report.rollouts) == (1, steps, steps, 2)
    assert learner.pending == [] and report.lags == [0, 0]
    assert report.stats["lr"] == pytest.approx(linear_lr(run.ppo, 0))
    learner.offer(first.collect(version=1)[0])
    assert learner.update().stats["lr"] == pytest.approx(linear_lr(run.ppo, steps))


def behaviour_log_prob(policy, table, rollout: Rollout, param_entropy_coef: float) -> np.ndarray:
    """The log-probabilities `policy` gives the actions of `rollout`, [T, N]."""
    with torch.no_grad():
        output = policy(torch.from_numpy(rollout.obs).flatten(0, 1), torch.from_numpy(rollout.action_sets()).flatten(0, 1),
                        policy.action_keys(torch.from_numpy(np.array(table.vectors))))
        log_prob, _ = log_prob_and_entropy(output, torch.from_numpy(rollout.choice).flatten(), torch.from_numpy(rollout.params).flatten(0, 1),
                                           param_entropy_coef)
    return log_prob.view(rollout.choice.shape).numpy().astype(np.float32)


def test_the_ratio_divides_by_the_behaviour_log_probabilities(run, table):
    """With one epoch of one minibatch the update sees the policy it started from, so its ratio
    is exp(log pi - logp) with logp the rollout's: shifted by d = +-0.3, the ratio is e^d."""
    config = run.model_copy(update={"ppo": run.ppo.model_copy(update={"minibatches": 1})})
    learner = new_learner(config, table)
    rollout, _ = Actor(config, table).collect()
    current = behaviour_log_prob(learner.policy, table, rollout, config.policy.param_entropy_coef)
    np.testing.assert_allclose(rollout.logp, current, atol=1e-5)
    shift = np.where(np.arange(rollout.logp.size).reshape(rollout.logp.shape) % 2 == 0, 0.3, -0.3).astype(np.float32)
    learner.offer(Rollout(**{**rollout.to_body(), "logp": current - shift}))
    stats = learner.update().stats
    # (e^d - 1) - d, averaged over d = +0.3 and -0.3; both ratios are outside [0.9, 1.1]
    kl = ((np.exp(0.3) - 1 - 0.3) + (np.exp(-0.3) - 1 + 0.3)) / 2
    assert stats["approx_kl"] == pytest.approx(kl, rel=1e-3)
    assert stats["clip_fraction"] == 1.0

    fresh = new_learner(config, table)
    fresh.offer(rollout)
    stats = fresh.update().stats
    assert stats["approx_kl"] == pytest.approx(0.0, abs=1e-6) and stats["clip_fraction"] == 0.0


def test_returns_bootstrap_truncations_from_the_truncated_observation_and_not_terminations(run, table):
    config = run.model_copy(update={"ppo": run.ppo.model_copy(update={"normalize_rewards": False})})
    learner = new_learner(config, table)
    rollout, _ = Actor(config, table).collect()
    assert rollout.truncated.any() and rollout.terminated.any(), "the rollout needs both kinds of episode end"
    batch = learner._batch([rollout])
    returns = batch.returns.view(rollout.reward.shape).numpy()
    with torch.no_grad():
        truncated_value = learner.policy.value(torch.from_numpy(np.array(rollout.truncated_obs))).numpy()
    gamma = config.ppo.gamma
    np.testing.assert_allclose(returns[rollout.truncated], rollout.reward[rollout.truncated] + gamma * truncated_value, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(returns[rollout.terminated], rollout.reward[rollout.terminated], rtol=1e-5, atol=1e-6)


def test_without_truncation_bootstrap_a_truncated_return_ends_with_its_last_reward(run, table):
    ppo = run.ppo.model_copy(update={"normalize_rewards": False, "bootstrap_truncation": False})
    config = run.model_copy(update={"ppo": ppo})
    rollout, _ = Actor(config, table).collect()
    assert rollout.truncated.any(), "the rollout needs a truncation"
    returns = new_learner(config, table)._batch([rollout]).returns.view(rollout.reward.shape).numpy()
    ended = rollout.truncated | rollout.terminated
    np.testing.assert_allclose(returns[ended], rollout.reward[ended], rtol=1e-5, atol=1e-6)


def test_an_update_does_not_depend_on_the_order_rollouts_arrived_in(run, table):
    rollouts = [Actor(run, table, f"actor-{i}", seed=i).collect()[0] for i in range(2)]
    results = []
    for order in (rollouts, rollouts[::-1]):
        learner = new_learner(run, table)
        for rollout in order:
            learner.offer(rollout)
        stats = learner.update().stats
        results.append((learner.weights(), stats))
    assert_same_weights(results[0][0], results[1][0])
    assert results[0][1] == results[1][1]


def test_a_checkpoint_restores_the_learner_and_the_next_update_is_the_same(run, table, tmp_path):
    first = new_learner(run, table)
    actor = Actor(run, table)
    for _ in range(3):
        first.offer(actor.collect(version=first.version)[0])
        first.update()
        follow(actor, first)
    assert not first.offer(actor.collect(version=0)[0])
    path = RunDir(tmp_path).learner_checkpoint
    first.save_checkpoint(path)

    second = new_learner(run.model_copy(update={"seed": run.seed + 1}), table)
    second.load_checkpoint(path)
    assert (second.version, second.env_steps, dict(second.dropped)) == (3, first.env_steps, {"stale": 1})
    assert torch.equal(second.generator.get_state(), first.generator.get_state())
    assert_same_weights(second.weights(), first.weights())
    assert second.reward_scaler.state_dict()["streams"] == first.reward_scaler.state_dict()["streams"]
    assert second.optimizer.state_dict()["state"].keys() == first.optimizer.state_dict()["state"].keys()
    for index, state in first.optimizer.state_dict()["state"].items():
        torch.testing.assert_close(second.optimizer.state_dict()["state"][index]["exp_avg_sq"], state["exp_avg_sq"], rtol=0, atol=0)

    rollout, _ = actor.collect(version=first.version)
    reports = []
    for learner in (first, second):
        learner.offer(rollout)
        reports.append(learner.update())
    assert reports[0].stats == reports[1].stats
    assert_same_weights(first.weights(), second.weights())


def test_a_learner_resumed_without_its_optimiser_state_would_diverge(run, table):
    """The check above can fail: a learner that only gets the weights does not match."""
    first = new_learner(run, table)
    actor = Actor(run, table)
    first.offer(actor.collect()[0])
    first.update()
    second = new_learner(run, table)
    second.policy.load_state_dict(first.policy.state_dict())
    second.version, second.env_steps = first.version, first.env_steps
    follow(actor, first)
    rollout, _ = actor.collect(version=1)
    for learner in (first, second):
        learner.offer(rollout)
        learner.update()
    assert any(not np.array_equal(a, b) for a, b in zip(first.weights().values(), second.weights().values()))


def test_damaged_checkpoints_are_refused_with_one_line(run, table, tmp_path):
    learner = new_learner(run, table)
    path = tmp_path / "learner.pt"
    learner.save_checkpoint(path)
    data = path.read_bytes()
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(data[: len(data) // 2])
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"not a checkpoint at all")
    foreign = tmp_path / "foreign.pt"
    torch.save({"model": torch.zeros(3)}, foreign)
    for bad, words in ((truncated, "corrupt or truncated"), (garbage, "corrupt or truncated"), (foreign, "not an actgen learner checkpoint"),
                       (tmp_path / "missing.pt", "no checkpoint")):
        with pytest.raises(UserError, match=words) as caught:
            new_learner(run, table).load_checkpoint(bad)
        assert "\n" not in str(caught.value)
    assert load_checkpoint_state(path, CPU)["version"] == 0


def test_published_weights_are_every_tensor_in_its_own_dtype(run, table):
    learner = new_learner(run, table)
    weights = learner.weights()
    state = learner.policy.state_dict()
    assert weights.keys() == state.keys()
    assert {name: str(array.dtype) for name, array in weights.items()} == {name: str(t.dtype).removeprefix("torch.") for name, t in state.items()}
    assert weights["obs_norm.mean"].dtype == np.float64  # the normaliser's statistics are not rounded
    assert_same_weights(weights, policy_tensors(learner.policy))


def test_the_observation_normaliser_learns_the_statistics_of_the_encoded_observations(table):
    run = smoke_config("ppo.epochs=1", "ppo.minibatches=2", "ppo.rollout_steps=32", "actor.envs_per_actor=4", "policy.observation_encoding=onehot")
    learner = new_learner(run, table)
    rollout, _ = Actor(run, table, policy=learner.policy).collect()
    learner.offer(rollout)
    learner.update()
    codes = rollout.obs.reshape(-1, rollout.obs.shape[-1])
    onehot = (codes[:, :, None] == np.arange(learner.policy.onehot_codes)).reshape(len(codes), -1)
    np.testing.assert_allclose(learner.policy.obs_norm.mean.numpy(), onehot.mean(axis=0), atol=1e-12)
    assert learner.policy.obs_norm.mean.shape == (81 * 12,)
