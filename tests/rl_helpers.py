"""Real components for the actor-learner tests: a smoke config, grid-world embeddings that need no
training (the ground-truth features), a policy, an agent and the rollouts it collects; and a
patient wait for what the bus delivers."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
import torch

from actgen.config import RunConfig, load_config
from actgen.embedding.table import EmbeddingTable
from actgen.envs.gridworld.suite import SUITE, ground_truth_features
from actgen.envs.vector import EpisodeSummary, VectorEnv
from actgen.policy.agent import Agent
from actgen.policy.build import make_policy
from actgen.policy.utility import UtilityPolicy
from actgen.ppo.rollout import Rollout, RolloutCollector

CLUSTERS = 10
LEARNER_START = "learner-start-1"
"""The incarnation of the learner the tests' rollouts and weights belong to (where no learner runs)."""


def smoke_config(*overrides: str) -> RunConfig:
    """The grid world's smoke preset with ground-truth embeddings and `key=value` overrides."""
    return load_config("gridworld", "smoke", ["embedding.method=ground_truth", *overrides])


def ground_truth_table(run: RunConfig) -> EmbeddingTable:
    """Every grid-world action's ground-truth features, with the run's splits and, in place of
    k-means, training clusters of equal size drawn at random."""
    splits = SUITE.splits(run)
    clusters = np.random.default_rng(run.seed).permutation(np.arange(len(splits.train)) % CLUSTERS)
    return EmbeddingTable.build(ground_truth_features(), splits, clusters, "ground_truth")


def training_env(run: RunConfig, table: EmbeddingTable, num_envs: int | None = None) -> VectorEnv:
    return SUITE.make_training_env(run, table, num_envs or run.actor.envs_per_actor)


def policy_for(run: RunConfig, table: EmbeddingTable) -> UtilityPolicy:
    return make_policy(run, SUITE.spec(run), table.dim)


def policy_tensors(policy: UtilityPolicy) -> dict[str, np.ndarray]:
    """The tensors of a policy as the learner publishes them (numpy arrays of their own dtypes)."""
    return {name: tensor.detach().numpy() for name, tensor in policy.state_dict().items()}


class Actor:
    """An actor without the bus: an agent with `policy`'s weights collecting rollouts."""

    def __init__(self, run: RunConfig, table: EmbeddingTable, name: str = "actor-0", seed: int = 0, policy: UtilityPolicy | None = None):
        self.env = training_env(run, table)
        self.agent = Agent(make_policy(run, SUITE.spec(run), table.dim), np.array(table.vectors), torch.device("cpu"), seed)
        if policy is not None:
            self.agent.load_weights(policy_tensors(policy))
        self.collector = RolloutCollector(self.env, run.ppo.rollout_steps, name, seed)
        self.model_id = table.model_id

    def collect(self, version: int = 0, incarnation: str = LEARNER_START) -> tuple[Rollout, list[EpisodeSummary]]:
        return self.collector.collect(self.agent.act, version, self.model_id, incarnation)


def eventually(probe: Callable[[], Any], what: str, patience: float) -> Any:
    """Poll `probe` until it returns something truthy, and return that; fail after `patience`
    seconds (a deadline for what should happen, never a measure of how fast it happens)."""
    deadline = time.monotonic() + patience
    while time.monotonic() < deadline:
        value = probe()
        if value:
            return value
        time.sleep(0.02)
    pytest.fail(f"never saw {what} in {patience:.0f} s")
