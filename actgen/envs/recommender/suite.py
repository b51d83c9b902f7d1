"""The recommender as actgen sees it: splits, given product features, vectorised env.

Its actions come with their representation (the products' latent vectors), so there are no action
datasets and nothing for an embedder to learn: the embedding method must be `ground_truth`.
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np

from actgen.config import RunConfig
from actgen.datasets import ActionDataset
from actgen.envs.action_sets import ActionSetSampler
from actgen.envs.recommender.dynamics import NUM_PRODUCTS, catalogue
from actgen.envs.recommender.env import OBSERVATION_SPACE, RecommenderVector
from actgen.envs.suite import EnvSuite
from actgen.errors import UserError
from actgen.splits import Splits, random_splits, reference_splits

RANDOM_SPLIT_FRACTIONS = (0.5, 0.25)
"""Train and validation fractions of a random split (the rest is test), as in the reference split."""


class RecommenderSuite(EnvSuite):
    name = "recommender"
    metric = "ctr"
    num_actions = NUM_PRODUCTS

    def observation_space(self, run: RunConfig) -> gym.spaces.Box:
        return OBSERVATION_SPACE

    def splits(self, run: RunConfig) -> Splits:
        if run.recommender.split == "reference":
            return reference_splits("reco_rnd")
        return random_splits(NUM_PRODUCTS, *RANDOM_SPLIT_FRACTIONS, run.seed)

    def generate_datasets(self, run: RunConfig, run_dir: Path, progress: bool = True) -> None:
        """Nothing to generate: the products' representation is given."""

    def dataset(self, run: RunConfig, run_dir: Path) -> ActionDataset:
        raise UserError(
            "the recommender's actions are described by given features and have no action dataset; "
            "use --set embedding.method=ground_truth"
        )

    def ground_truth_features(self, run: RunConfig) -> np.ndarray:
        return catalogue(run.recommender.catalogue_seed).features(run.recommender.include_mu)

    def make_vector_env(self, run: RunConfig, num_envs: int, sampler: ActionSetSampler) -> RecommenderVector:
        return RecommenderVector(num_envs, sampler, run.recommender.max_steps, run.recommender.catalogue_seed)


SUITE = RecommenderSuite()
