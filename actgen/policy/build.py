"""Building the policy a run trains, the same way in every service."""

from __future__ import annotations

import numpy as np

from actgen.config import RunConfig
from actgen.embedding.table import EmbeddingTable
from actgen.envs.spec import EnvSpec
from actgen.errors import UserError
from actgen.policy.baselines import DistancePolicy, NearestNeighbourPolicy, Policy
from actgen.policy.utility import UtilityPolicy, takes_onehot

STD_FLOOR = 1e-6
"""Added to each dimension's standard deviation before dividing by it."""


def policy_embeddings(run: RunConfig, table: EmbeddingTable) -> np.ndarray:
    """The action embeddings as the policy sees them: float32 [A, d]."""
    vectors = np.array(table.vectors, dtype=np.float32)
    if not run.policy.standardize_embeddings:
        return vectors
    train = vectors[table.splits.train]
    return ((vectors - train.mean(axis=0)) / (train.std(axis=0) + STD_FLOOR)).astype(np.float32)


POLICIES: dict[str, type[Policy]] = {"utility": UtilityPolicy, "nearest": NearestNeighbourPolicy, "distance": DistancePolicy}
"""The policy of each `policy.kind`."""


def make_policy(run: RunConfig, spec: EnvSpec, embedding_dim: int) -> Policy:
    """The policy `run` trains (of `policy.kind`) in the env `spec` describes, over embeddings of `embedding_dim`."""
    space = spec.observation_space
    if run.policy.observation_encoding == "onehot" and not takes_onehot(space):
        raise UserError(f"policy.observation_encoding=onehot needs observations of integer codes; {spec.name} observes {space}")
    policy = POLICIES[run.policy.kind]
    if run.policy.params_given_choice and (run.policy.kind != "utility" or not spec.head.params_may_depend_on_choice):
        raise UserError(f"policy.params_given_choice needs policy.kind=utility and an env whose parameters apply to the chosen action; {spec.name} with {run.policy.kind}")
    return policy(space, embedding_dim, run.policy, spec.head, normalize_observations=run.ppo.normalize_observations, seed=run.seed,
                  observed_actions=spec.observed_actions)
