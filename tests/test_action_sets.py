"""Samplers of each episode's available actions: fixed, uniform (Eq. 6) and cluster-balanced (Eq. 7)."""

from __future__ import annotations

import numpy as np
import pytest

from actgen.config import SamplingConfig
from actgen.envs.action_sets import ClusterBalancedSets, FixedSet, UniformSets, fixed_training_ids, training_sampler
from actgen.splits import reference_splits

TRAIN = reference_splits("grid_rnd").train
CLUSTERS = 10
DRAWS = 2000


def equal_clusters(pool: np.ndarray, k: int, seed: int = 0) -> np.ndarray:
    """Cluster labels of `pool`: k clusters whose sizes differ by at most one, members at random."""
    return np.random.default_rng(seed).permutation(np.arange(len(pool)) % k)


def draws(sampler, seed: int = 0, count: int = DRAWS) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.stack([sampler.sample(rng) for _ in range(count)])


def clusters_touched(sets: np.ndarray, pool: np.ndarray, cluster_of: np.ndarray) -> np.ndarray:
    """How many distinct clusters each set draws from."""
    label = dict(zip(pool.tolist(), cluster_of.tolist()))
    return np.array([len({label[a] for a in row}) for row in sets.tolist()])


def test_fixed_set_is_the_same_every_episode_and_a_copy():
    sampler = FixedSet(np.array([7, 3, 9]))
    first = sampler.sample(np.random.default_rng(0))
    first[0] = -1
    assert sampler.sample(np.random.default_rng(1)).tolist() == [7, 3, 9] and sampler.set_size == 3


def test_the_fixed_set_is_the_training_split_or_the_same_subset_of_it_in_every_run():
    whole = training_sampler(SamplingConfig(mode="fixed"), TRAIN, np.zeros(len(TRAIN), dtype=np.int64))
    assert whole.sample(np.random.default_rng(0)).tolist() == TRAIN.tolist()
    sampling = SamplingConfig(mode="fixed", fixed_set_size=200)
    subset = fixed_training_ids(sampling, TRAIN)
    assert len(subset) == len(np.unique(subset)) == 200 and np.isin(subset, TRAIN).all()
    assert np.all(np.diff(subset) > 0)
    assert fixed_training_ids(sampling, TRAIN).tolist() == subset.tolist()
    # a draw from the whole split, not its first ids: its mean id is near the split's
    assert abs(subset.mean() - TRAIN.mean()) < 0.1 * (TRAIN.max() - TRAIN.min())
    sampler = training_sampler(sampling, TRAIN, np.zeros(len(TRAIN), dtype=np.int64))
    assert sampler.set_size == 200 and sampler.sample(np.random.default_rng(5)).tolist() == subset.tolist()
    with pytest.raises(ValueError, match="does not fit"):
        fixed_training_ids(SamplingConfig(mode="fixed", fixed_set_size=len(TRAIN) + 1), TRAIN)


def test_uniform_sets_are_distinct_actions_of_the_pool_and_use_all_of_it():
    sets = draws(UniformSets(TRAIN, 50))
    assert sets.shape == (DRAWS, 50) and sets.dtype == np.int64
    assert all(len(np.unique(row)) == 50 for row in sets)
    assert np.isin(sets, TRAIN).all()
    counts = np.unique(sets, return_counts=True)[1]
    # each action is expected 2000 * 50 / 512 = 195 times (standard deviation about 13)
    assert len(counts) == len(TRAIN) and counts.min() > 130 and counts.max() < 260


def test_samplers_are_deterministic_for_a_seed():
    cluster_of = equal_clusters(TRAIN, CLUSTERS)
    for sampler in (UniformSets(TRAIN, 50), ClusterBalancedSets(TRAIN, cluster_of, 50)):
        np.testing.assert_array_equal(draws(sampler, seed=4, count=20), draws(sampler, seed=4, count=20))
        assert not np.array_equal(draws(sampler, seed=4, count=20), draws(sampler, seed=5, count=20))


def test_cluster_balanced_sets_come_from_half_the_clusters_and_use_every_cluster():
    cluster_of = equal_clusters(TRAIN, CLUSTERS)
    sets = draws(ClusterBalancedSets(TRAIN, cluster_of, 50, cluster_fraction=0.5))
    assert sets.shape == (DRAWS, 50)
    assert all(len(np.unique(row)) == 50 for row in sets)
    assert np.isin(sets, TRAIN).all()
    touched = clusters_touched(sets, TRAIN, cluster_of)
    assert touched.max() == 5
    assert (touched == 5).mean() > 0.95  # 50 draws from 5 clusters of about 51 miss one rarely
    label = dict(zip(TRAIN.tolist(), cluster_of.tolist()))
    used = np.bincount([label[a] for a in sets.ravel().tolist()], minlength=CLUSTERS)
    # every cluster serves about half the sets: 2000 * 50 / 10 = 10,000 draws each
    assert used.min() > 9000 and used.max() < 11000


def test_cluster_balanced_sets_add_clusters_until_the_set_fits():
    cluster_of = equal_clusters(TRAIN, CLUSTERS)  # sizes 51 and 52: 5 clusters hold at most 258
    sets = draws(ClusterBalancedSets(TRAIN, cluster_of, 300, cluster_fraction=0.5), count=200)
    assert all(len(np.unique(row)) == 300 for row in sets)
    touched = clusters_touched(sets, TRAIN, cluster_of)
    assert touched.max() == 6 and touched.min() >= 6


def test_cluster_fraction_one_draws_from_the_whole_pool():
    cluster_of = equal_clusters(TRAIN, CLUSTERS)
    sets = draws(ClusterBalancedSets(TRAIN, cluster_of, 50, cluster_fraction=1.0), count=200)
    assert np.median(clusters_touched(sets, TRAIN, cluster_of)) == CLUSTERS


def test_uneven_clusters_and_labels_that_are_not_0_to_k():
    pool = np.arange(100, 130)
    cluster_of = np.array([7] * 2 + [3] * 8 + [11] * 20)
    sets = draws(ClusterBalancedSets(pool, cluster_of, 5, cluster_fraction=0.34), count=500)
    touched = clusters_touched(sets, pool, cluster_of)
    # one cluster of three per set; the cluster of two cannot hold five actions, so another joins it
    small = np.isin(sets, pool[:2]).any(axis=1)
    assert (touched[~small] == 1).all() and (touched[small] == 2).all() and small.any()


@pytest.mark.parametrize(
    "make",
    [
        lambda: UniformSets(TRAIN, 0),
        lambda: UniformSets(TRAIN, len(TRAIN) + 1),
        lambda: ClusterBalancedSets(TRAIN, equal_clusters(TRAIN, CLUSTERS)[:-1], 50),
        lambda: ClusterBalancedSets(TRAIN, equal_clusters(TRAIN, CLUSTERS), len(TRAIN) + 1),
        lambda: ClusterBalancedSets(TRAIN, equal_clusters(TRAIN, CLUSTERS), 50, cluster_fraction=0.0),
    ],
    ids=["empty-set", "set-larger-than-pool", "labels-do-not-match-pool", "cluster-set-too-large", "no-clusters"],
)
def test_impossible_samplers_are_refused(make):
    with pytest.raises(ValueError):
        make()


def test_an_episode_set_is_the_one_given_in_the_options_or_else_a_draw():
    sampler = UniformSets(np.arange(100), 5)
    given = np.array([7, 3, 9, 1, 0])
    chosen = sampler.episode_set({"action_set": given}, np.random.default_rng(0))
    assert chosen.tolist() == given.tolist() and chosen.dtype == np.int64 and chosen is not given
    drawn = sampler.episode_set(None, np.random.default_rng(4))
    assert drawn.tolist() == sampler.sample(np.random.default_rng(4)).tolist()
    with pytest.raises(ValueError, match="5 ids"):
        sampler.episode_set({"action_set": given[:4]}, np.random.default_rng(0))
