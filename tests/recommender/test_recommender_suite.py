"""The recommender's EnvSuite and presets: splits, set sizes, given features, no datasets."""

from importlib import resources

import numpy as np
import pytest

from actgen.config import load_config
from actgen.envs.action_sets import UniformSets
from actgen.envs.recommender.dynamics import catalogue
from actgen.envs.suite import get_suite
from actgen.errors import UserError

PRESETS = ("smoke", "local", "paper")


@pytest.fixture(scope="module")
def suite():
    return get_suite("recommender")


def test_suite_identity(suite):
    assert (suite.name, suite.metric, suite.num_actions) == ("recommender", "ctr", 10_000)


def test_reference_split_is_5000_2500_2500_of_all_products(suite):
    splits = suite.splits(load_config("recommender", "local"))
    assert (len(splits.train), len(splits.val), len(splits.test)) == (5_000, 2_500, 2_500)
    np.testing.assert_array_equal(np.sort(np.concatenate([splits.train, splits.val, splits.test])), np.arange(10_000))
    # the reference's own train list, in its order
    reference_train = np.load(resources.files("actgen.data").joinpath("splits", "reco_rnd_train.npy").open("rb"))
    np.testing.assert_array_equal(splits.train, reference_train)


def test_random_split_has_the_same_sizes_and_follows_the_seed(suite):
    run = load_config("recommender", "local", ["recommender.split=random"], seed=3)
    splits = suite.splits(run)
    assert (len(splits.train), len(splits.val), len(splits.test)) == (5_000, 2_500, 2_500)
    again = suite.splits(load_config("recommender", "local", ["recommender.split=random"], seed=3))
    other = suite.splits(load_config("recommender", "local", ["recommender.split=random"], seed=4))
    np.testing.assert_array_equal(splits.train, again.train)
    assert not np.array_equal(splits.train, other.train)


@pytest.mark.parametrize("preset", PRESETS)
def test_presets_train_with_sets_of_500_and_evaluate_with_sets_of_50(suite, preset):
    run = load_config("recommender", preset)
    assert run.sampling.mode == "uniform"
    assert (run.sampling.set_size, run.sampling.eval_set_size) == (500, 50)
    splits = suite.splits(run)
    train_env = suite.make_vector_env(run, 8, UniformSets(splits.train, run.sampling.set_size))
    eval_env = suite.make_vector_env(run, 8, UniformSets(splits.test, run.sampling.eval_set_size))
    train_env.reset(seed=0)
    eval_env.reset(seed=0)
    assert train_env.action_sets.shape == (8, 500) and np.isin(train_env.action_sets, splits.train).all()
    assert eval_env.action_sets.shape == (8, 50) and np.isin(eval_env.action_sets, splits.test).all()
    assert train_env.users.max_steps == run.recommender.max_steps


def test_ground_truth_features_are_beta_or_beta_and_mu(suite):
    plain = suite.ground_truth_features(load_config("recommender", "local"))
    with_mu = suite.ground_truth_features(load_config("recommender", "local", ["recommender.include_mu=true"]))
    assert plain.shape == (10_000, 16) and with_mu.shape == (10_000, 17)
    assert plain.dtype == with_mu.dtype == np.float32
    np.testing.assert_allclose(plain, catalogue().beta, rtol=1e-6)
    np.testing.assert_allclose(with_mu[:, 16], catalogue().mu, rtol=1e-6)


def test_catalogue_seed_changes_the_products_everywhere(suite):
    run = load_config("recommender", "local", ["recommender.catalogue_seed=5"])
    features = suite.ground_truth_features(run)
    env = suite.make_vector_env(run, 2, UniformSets(np.arange(10), 3))
    assert env.users.products is catalogue(5)
    np.testing.assert_allclose(features, catalogue(5).beta, rtol=1e-6)


def test_there_are_no_action_datasets(suite, tmp_path):
    run = load_config("recommender", "smoke")
    suite.generate_datasets(run, tmp_path)
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(UserError, match="ground_truth"):
        suite.dataset(run, tmp_path)


def test_bad_max_steps_is_a_user_error():
    with pytest.raises(UserError, match="max_steps"):
        load_config("recommender", "local", ["recommender.max_steps=0"])
