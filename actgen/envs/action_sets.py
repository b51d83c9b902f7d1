"""Which actions are available in an episode: samplers of action sets (paper Eq. 6-7).

Every environment draws a new available set from its sampler at the start of each episode; the
policy chooses an index into that set, and the environment maps it to the global action id.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from actgen.config import SamplingConfig


class ActionSetSampler(ABC):
    """Draws the available actions (global ids) of one episode."""

    set_size: int

    @abstractmethod
    def sample(self, rng: np.random.Generator) -> np.ndarray:
        """An int64 array of `set_size` distinct global action ids."""

    def episode_set(self, options: dict | None, rng: np.random.Generator) -> np.ndarray:
        """The set of an episode a gymnasium `reset` starts: `options["action_set"]` where given
        (it must hold `set_size` ids), otherwise a draw from `rng`."""
        if not options or "action_set" not in options:
            return self.sample(rng)
        action_set = np.asarray(options["action_set"], dtype=np.int64).copy()
        if action_set.shape != (self.set_size,):
            raise ValueError(f"action_set must hold {self.set_size} ids")
        return action_set


class FixedSet(ActionSetSampler):
    """The same set every episode, in the given order (the "no changing action sets" variant)."""

    def __init__(self, ids: np.ndarray):
        self.ids = np.asarray(ids, dtype=np.int64).copy()
        self.set_size = len(self.ids)

    def sample(self, rng: np.random.Generator) -> np.ndarray:
        return self.ids.copy()


class UniformSets(ActionSetSampler):
    """`set_size` actions drawn uniformly without replacement from a pool (Eq. 6)."""

    def __init__(self, pool: np.ndarray, set_size: int):
        self.pool = np.asarray(pool, dtype=np.int64)
        if not 0 < set_size <= len(self.pool):
            raise ValueError(f"set size {set_size} does not fit a pool of {len(self.pool)} actions")
        self.set_size = set_size

    def sample(self, rng: np.random.Generator) -> np.ndarray:
        return rng.choice(self.pool, size=self.set_size, replace=False)


class ClusterBalancedSets(ActionSetSampler):
    """Cluster-balanced sets (Eq. 7): pick a subset of the clusters, then actions from them only.

    A fraction of the clusters is drawn without replacement; the set is drawn uniformly from the
    union of their members. Clusters are added one at a time (in random order) until the union
    holds at least `set_size` actions, so any set size fits.
    """

    def __init__(self, pool: np.ndarray, cluster_of: np.ndarray, set_size: int, cluster_fraction: float = 0.5):
        pool = np.asarray(pool, dtype=np.int64)
        cluster_of = np.asarray(cluster_of, dtype=np.int64)
        if pool.shape != cluster_of.shape:
            raise ValueError("pool and cluster_of must have the same length")
        if not 0 < set_size <= len(pool):
            raise ValueError(f"set size {set_size} does not fit a pool of {len(pool)} actions")
        if not 0.0 < cluster_fraction <= 1.0:
            raise ValueError("cluster_fraction must be in (0, 1]")
        labels = np.unique(cluster_of)
        self.members = [pool[cluster_of == label] for label in labels]
        self.clusters_per_set = max(1, round(cluster_fraction * len(labels)))
        self.set_size = set_size

    def sample(self, rng: np.random.Generator) -> np.ndarray:
        order = rng.permutation(len(self.members))
        chosen = list(order[: self.clusters_per_set])
        candidates = sum(len(self.members[i]) for i in chosen)
        for extra in order[self.clusters_per_set :]:
            if candidates >= self.set_size:
                break
            chosen.append(extra)
            candidates += len(self.members[extra])
        union = np.concatenate([self.members[i] for i in chosen])
        return rng.choice(union, size=self.set_size, replace=False)


FIXED_SUBSET_SEED = 42
"""Seed of the fixed set where it is a subset of the training split: the same actions in every run
and seed, as in the reference (its recommender's fixed set is a RandomState(42) draw of 2,000 of
the 5,000 training products)."""


def fixed_training_ids(sampling: SamplingConfig, train_ids: np.ndarray) -> np.ndarray:
    """The actions of the fixed set: the whole training split in its order, or the
    `sampling.fixed_set_size` of them drawn with FIXED_SUBSET_SEED, in id order."""
    size = sampling.fixed_set_size
    if size == 0:
        return np.asarray(train_ids, dtype=np.int64)
    if size > len(train_ids):
        raise ValueError(f"a fixed set of {size} actions does not fit a training split of {len(train_ids)}")
    return np.sort(np.random.default_rng(FIXED_SUBSET_SEED).choice(train_ids, size=size, replace=False))


def training_sampler(sampling: SamplingConfig, train_ids: np.ndarray, cluster_of: np.ndarray) -> ActionSetSampler:
    """The sampler of training episodes' sets: cluster-balanced, uniform, or the same fixed set
    every episode ("fixed": the paper's ablation without changing action sets)."""
    if sampling.mode == "clusters":
        return ClusterBalancedSets(train_ids, cluster_of, sampling.set_size, sampling.cluster_fraction)
    if sampling.mode == "uniform":
        return UniformSets(train_ids, sampling.set_size)
    if sampling.mode == "fixed":
        return FixedSet(fixed_training_ids(sampling, train_ids))
    raise ValueError(f"unknown sampling mode {sampling.mode!r}")
