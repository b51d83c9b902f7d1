"""A run's trained policy, to act with from Python (`actgen.load`).

The policy is the one the run's evaluator validated (or the learner's latest), with the run's action
embeddings; it acts on one observation at a time, given the actions available in it either by their
ids (actions of the run's environment) or by their embeddings (any action the embedder can embed,
in the space of `embeddings.npz`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
import torch

from actgen.config import RunConfig
from actgen.embedding.table import EmbeddingTable
from actgen.envs.spec import EnvSpec
from actgen.envs.suite import get_suite
from actgen.policy.build import make_policy, policy_embeddings
from actgen.policy.baselines import Policy, sample_actions
from actgen.ppo.learner import run_policy_weights
from actgen.runs import RunDir
from actgen.splits import OUTSIDE, Splits

WEIGHTS = ("best", "latest")


@dataclass
class TrainedPolicy:
    """A trained policy and what it acts in: `act` chooses among the available actions."""

    config: RunConfig
    spec: EnvSpec
    """The run's environment as the policy sees it: observation space, action head, action count."""
    table: EmbeddingTable
    version: int
    """The weights version loaded."""
    policy: Policy
    rng: np.random.Generator
    """The draws of `act(..., deterministic=False)`."""

    def __post_init__(self) -> None:
        self.policy.eval()
        with torch.no_grad():
            embeddings = torch.from_numpy(policy_embeddings(self.config, self.table))
            self.policy.use_action_embeddings(embeddings)
            self._table_keys = self.policy.action_keys(embeddings)

    @property
    def embeddings(self) -> np.ndarray:
        """float32 [A, d]: the embedding of each of the run's actions, row = action id."""
        return self.table.vectors

    @property
    def splits(self) -> Splits:
        """The run's train / validation / test action ids (the policy trained on `splits.train` only)."""
        return self.table.splits

    @torch.no_grad()
    def act(self, observation: np.ndarray, action_ids: np.ndarray | None = None, embeddings: np.ndarray | None = None,
            deterministic: bool = True) -> tuple[int, np.ndarray]:
        """(index, params) for one observation, given the available actions by `action_ids` [K]
        or by their `embeddings` [K, d] (one of the two).

        `index` is the position of the chosen action among the K given (K itself means "stop" in
        an env whose head has a stop choice); `params` [P] are its continuous parameters in
        [-1, 1], as the run's environments take them (empty without any). `deterministic` takes
        the most likely choice (and the parameters' mean) instead of drawing them.
        """
        if (action_ids is None) == (embeddings is None):
            raise ValueError("give the available actions either as action_ids or as embeddings")
        if action_ids is not None:
            keys, action_set = self._table_keys, self._known_actions(action_ids)
        else:
            keys, action_set = self._keys_of(embeddings)
        output = self.policy(self._batch_of_one(observation), torch.from_numpy(action_set)[None], keys)
        choice, params, _ = sample_actions(output, self.rng, deterministic)
        return int(choice[0]), params[0, : self.spec.head.param_dim]  # a policy's own columns (its point) are not the env's

    def _batch_of_one(self, observation: np.ndarray) -> torch.Tensor:
        space = self.spec.observation_space
        observation = np.asarray(observation, dtype=space.dtype)
        if observation.shape != space.shape:
            raise ValueError(f"an observation of {self.spec.name} has shape {space.shape}, not {observation.shape}")
        return torch.from_numpy(observation)[None]

    def _known_actions(self, action_ids: np.ndarray) -> np.ndarray:
        ids = np.asarray(action_ids, dtype=np.int64)
        if ids.ndim != 1 or len(ids) == 0 or (ids < 0).any() or (ids >= len(self.table.ids)).any():
            raise ValueError(f"action_ids must be a non-empty list of action ids 0 .. {len(self.table.ids) - 1}")
        return ids

    def _keys_of(self, embeddings: np.ndarray) -> tuple[torch.Tensor, np.ndarray]:
        """The policy's keys of actions given by their raw embeddings, standardised as the run's are."""
        vectors = np.asarray(embeddings, dtype=np.float32)
        if vectors.ndim != 2 or len(vectors) == 0 or vectors.shape[1] != self.table.dim:
            raise ValueError(f"embeddings must be [K, {self.table.dim}] with K >= 1, not {list(vectors.shape)}")
        extended = _table_with(self.table, vectors)
        standardised = policy_embeddings(self.config, extended)[len(self.table.ids):]
        return self.policy.action_keys(torch.from_numpy(standardised)), np.arange(len(vectors), dtype=np.int64)


def _table_with(table: EmbeddingTable, vectors: np.ndarray) -> EmbeddingTable:
    """`table` with `vectors` appended as actions in no split, so that they are standardised with
    the statistics of the same training actions."""
    count, added = len(table.ids), len(vectors)
    outside = np.full(added, OUTSIDE, dtype=np.int64)
    return EmbeddingTable(ids=np.arange(count + added, dtype=np.int64), vectors=np.concatenate([table.vectors, vectors]),
                          split=np.concatenate([table.split, outside]), cluster=np.concatenate([table.cluster, outside]),
                          method=table.method, model_id=table.model_id)


def load_policy(run_dir: str | os.PathLike, weights: str = "best", seed: int | None = None) -> TrainedPolicy:
    """The policy of a run directory: its best validated weights ("best") or the learner's latest
    checkpoint ("latest"); `seed` seeds the draws of non-deterministic `act` (default: the run's)."""
    if weights not in WEIGHTS:
        raise ValueError(f"weights must be one of {WEIGHTS}, not {weights!r}")
    run = RunDir(run_dir)
    config = run.read_config()
    table = EmbeddingTable.load(run.embeddings)
    spec = get_suite(config.env).spec(config)
    version, tensors = run_policy_weights(run, weights)
    policy = make_policy(config, spec, table.dim)
    policy.load_state_dict({name: torch.from_numpy(np.array(array)) for name, array in tensors.items()})
    rng = np.random.default_rng(config.seed if seed is None else seed)
    return TrainedPolicy(config, spec, table, version, policy, rng)
