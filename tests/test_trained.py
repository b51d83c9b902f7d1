"""A trained policy from Python (issue 21 item 9): `actgen.load(run_dir)` acts as the run's evaluator
does, given the available actions by id or by embedding; the README's example runs as written
against a small run directory."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import torch

import actgen
from actgen.errors import UserError
from actgen.policy.agent import Agent
from actgen.policy.build import policy_embeddings
from actgen.runs import RunDir
from rl_helpers import ground_truth_table, policy_for, policy_tensors, smoke_config, training_env

ROOT = Path(__file__).resolve().parents[1]
README_RUN = "runs/gridworld-smoke"
"""The run directory the README's example loads."""
BEST_VERSION = 7


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> RunDir:
    """A run directory with what `actgen.load` reads: config, embeddings and best weights (weights
    moved off their initial values at random: what is tested is that they are used as the run uses them)."""
    config = smoke_config("ppo.normalize_observations=false")
    run = RunDir(tmp_path_factory.mktemp("trained") / "gridworld-smoke").prepare(config)
    table = ground_truth_table(config)
    table.save(run.embeddings)
    torch.manual_seed(0)
    policy = policy_for(config, table)
    with torch.no_grad():
        for tensor in policy.parameters():
            tensor.add_(0.1 * torch.randn_like(tensor))  # weights unlike the initial ones
    run.save_best_weights(BEST_VERSION, policy_tensors(policy), 0.5)
    return run


def test_the_loaded_policy_chooses_as_the_runs_agent_does(run_dir):
    policy = actgen.load(run_dir)
    config = run_dir.read_config()
    assert policy.version == BEST_VERSION and policy.spec.name == "gridworld" and policy.embeddings.shape == (1024, 12)
    agent = Agent(policy_for(config, policy.table), policy_embeddings(config, policy.table), torch.device("cpu"), 0, deterministic=True)
    agent.load_weights(run_dir.load_best_weights()[1])
    env = training_env(config, policy.table, num_envs=8)
    observations = env.reset(3)
    choices, params, _ = agent.act(observations, env.action_sets)
    for observation, action_set, choice, param in zip(observations, env.action_sets, choices, params):
        index, chosen_params = policy.act(observation, action_ids=action_set)
        assert index == choice
        np.testing.assert_array_equal(chosen_params, param)
    assert len(set(choices.tolist())) > 1, "a policy that picks one position everywhere tests little"
    env.close()


def test_actions_given_by_embedding_are_chosen_as_the_same_actions_given_by_id(run_dir):
    policy = actgen.load(run_dir)
    rng = np.random.default_rng(1)
    observation = policy.spec.observation_space.sample()
    for _ in range(5):
        ids = rng.choice(policy.splits.test, size=policy.spec.eval_set_size, replace=False)
        index, params = policy.act(observation, action_ids=ids)
        assert policy.act(observation, embeddings=policy.embeddings[ids])[0] == index
        assert 0 <= index < len(ids) and params.shape == (0,)


def test_drawn_choices_follow_the_seed_and_vary(run_dir):
    first, second = actgen.load(run_dir, seed=5), actgen.load(run_dir, seed=5)
    env = training_env(first.config, first.table, num_envs=1)
    observation, ids = env.reset(3)[0], env.action_sets[0]
    env.close()
    drawn = [first.act(observation, action_ids=ids, deterministic=False)[0] for _ in range(20)]
    assert drawn == [second.act(observation, action_ids=ids, deterministic=False)[0] for _ in range(20)]
    assert len(set(drawn)) > 1


def test_a_wrong_request_is_refused_in_words(run_dir, tmp_path):
    policy = actgen.load(run_dir)
    observation = policy.spec.observation_space.sample()
    with pytest.raises(ValueError, match="either as action_ids or as embeddings"):
        policy.act(observation)
    with pytest.raises(ValueError, match="action ids 0 .. 1023"):
        policy.act(observation, action_ids=[3, 1024])
    with pytest.raises(ValueError, match=r"embeddings must be \[K, 12\]"):
        policy.act(observation, embeddings=np.zeros((4, 3)))
    with pytest.raises(ValueError, match=r"has shape \(81,\)"):
        policy.act(observation[:10], action_ids=[1, 2])
    with pytest.raises(UserError, match="no checkpoint at"):
        actgen.load(run_dir, weights="latest")
    with pytest.raises(UserError):
        actgen.load(tmp_path / "no-run")


def readme_example() -> str:
    section = (ROOT / "README.md").read_text().split("## Using a trained policy from Python", 1)[1].split("\n## ", 1)[0]
    (code,) = re.findall(r"```python\n(.*?)```", section, flags=re.S)
    return code


def test_the_readme_example_runs(run_dir, capsys):
    code = readme_example()
    assert README_RUN in code
    exec(compile(code.replace(README_RUN, str(run_dir)), "README.md", "exec"), {})
    assert re.fullmatch(rf"version {BEST_VERSION}: success (True|False)\n", capsys.readouterr().out)


def test_a_nearest_neighbour_run_acts_with_the_available_action_nearest_its_point(tmp_path):
    """A baseline's policy loads too, and `act` gives the env's parameters only (none here), not its point."""
    config = smoke_config("ppo.normalize_observations=false", "policy.kind=nearest")
    run = RunDir(tmp_path / "gridworld-nearest").prepare(config)
    table = ground_truth_table(config)
    table.save(run.embeddings)
    run.save_best_weights(1, policy_tensors(policy_for(config, table)), 0.0)
    policy = actgen.load(run)
    env = training_env(config, table, num_envs=1)
    index, params = policy.act(env.reset(0)[0], action_ids=env.action_sets[0])
    assert 0 <= index < env.set_size and params.shape == (0,)
    env.close()
