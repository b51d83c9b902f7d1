"""The grid world as actgen sees it: splits, datasets, ground-truth features, vectorised env."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np

from actgen.config import RunConfig
from actgen.datasets import ActionDataset, dataset_cache
from actgen.embedding.codecs import GaussianDisplacements, GaussianFeatures, GaussianMoves, OneHotCoordinates, SampleCodec
from actgen.embedding.quality import linear_probe_r2, nearest_neighbour_agreement
from actgen.envs.action_sets import ActionSetSampler
from actgen.envs.gridworld import datasets
from actgen.envs.gridworld.dynamics import DIRECTION_DELTAS, MOVES_PER_ACTION, NUM_ACTIONS, macro_moves
from actgen.envs.gridworld.env import OBSERVATION_SPACE, GridworldVector
from actgen.envs.suite import EnvSuite
from actgen.runs import RunDir
from actgen.splits import Splits, random_splits, reference_splits


def ground_truth_features() -> np.ndarray:
    """The total displacement (2) and the five per-move displacements (5 x 2) of every action: [1024, 12]."""
    moves = DIRECTION_DELTAS[macro_moves(np.arange(NUM_ACTIONS))]  # [1024, 5, 2]
    return np.concatenate([moves.sum(axis=1), moves.reshape(NUM_ACTIONS, -1)], axis=1).astype(np.float32)


class GridworldSuite(EnvSuite):
    name = "gridworld"
    metric = "success"
    num_actions = NUM_ACTIONS

    def observation_space(self, run: RunConfig) -> gym.spaces.Box:
        return OBSERVATION_SPACE

    def has_learned_embedder(self, run: RunConfig) -> bool:
        return True

    def splits(self, run: RunConfig) -> Splits:
        if run.gridworld.split == "reference":
            return reference_splits("grid_rnd")
        return random_splits(NUM_ACTIONS, 0.5, 0.25, run.seed)

    def generate_datasets(self, run: RunConfig, run_dir: Path, progress: bool = True) -> None:
        datasets.generate_datasets(run.gridworld.dataset, run.seed, self._dataset_dir(run_dir), progress, dataset_cache(__package__))

    def dataset(self, run: RunConfig, run_dir: Path) -> ActionDataset:
        return ActionDataset(self._dataset_dir(run_dir))

    def ground_truth_features(self, run: RunConfig) -> np.ndarray:
        return ground_truth_features()

    def make_vector_env(self, run: RunConfig, num_envs: int, sampler: ActionSetSampler) -> GridworldVector:
        return GridworldVector(num_envs, sampler, run.gridworld.max_steps)

    def sample_codec(self, run: RunConfig, dataset: ActionDataset, train_ids: np.ndarray) -> SampleCodec:
        size = run.gridworld.dataset.grid_size
        if run.gridworld.encoding == "onehot":
            return OneHotCoordinates(coordinates=2, classes=size)
        if run.gridworld.encoding == "displacement":
            return GaussianDisplacements(scale=np.full(2, MOVES_PER_ACTION, dtype=np.float32))
        if run.gridworld.encoding == "moves":
            return GaussianMoves(scale=np.ones(2, dtype=np.float32))
        centre = np.full(2, (size - 1) / 2, dtype=np.float32)
        scale = centre if run.gridworld.xy_cells_per_unit is None else np.full(2, run.gridworld.xy_cells_per_unit, dtype=np.float32)
        return GaussianFeatures(offset=centre, scale=scale)

    def embedding_quality(self, run: RunConfig, vectors: np.ndarray, splits: Splits) -> dict[str, float]:
        features = ground_truth_features()
        total, moves = features[:, :2], features[:, 2:]
        return {
            "probe_r2_test": linear_probe_r2(vectors, total, splits.train, splits.test),
            "probe_r2_moves_test": linear_probe_r2(vectors, moves, splits.train, splits.test),
            "nn_same_displacement_test": nearest_neighbour_agreement(vectors, total, splits.train, splits.test),
        }

    @staticmethod
    def _dataset_dir(run_dir: Path) -> Path:
        return RunDir(run_dir).datasets("gridworld")


SUITE = GridworldSuite()
