"""Grid-world action datasets: each macro-action executed from random cells of an empty grid.

The grid is `grid_size` x `grid_size` with border walls and nothing else. One sample places the
agent on a uniformly random free cell and executes the five moves (walls block); it records the
six positions, start included, as uint8 (x, y) pairs: shape [6, 2].
"""

from __future__ import annotations

from functools import partial
from pathlib import Path

import numpy as np

from actgen.envs.gridworld.config import GridDatasetConfig
from actgen.envs.gridworld.dynamics import (
    DIRECTION_DELTAS,
    MOVES_PER_ACTION,
    NUM_ACTIONS,
    macro_moves,
)
from actgen.datasets import ActionDataset, DatasetCache, Manifest, action_rng, generate


def manifest(config: GridDatasetConfig, seed: int) -> Manifest:
    return Manifest(
        env="gridworld",
        kind="trajectory",
        num_actions=NUM_ACTIONS,
        samples_per_action=config.trajectories_per_action,
        sample_shape=(MOVES_PER_ACTION + 1, 2),
        dtype="uint8",
        seed=seed,
        chunk_actions=config.chunk_actions,
        settings={"grid_size": config.grid_size},
    )


def trajectories(action_ids: np.ndarray, grid_size: int, samples: int, seed: int) -> np.ndarray:
    """The positions visited by each action from `samples` random starts: uint8 [n, samples, 6, 2]."""
    action_ids = np.asarray(action_ids, dtype=np.int64)
    starts = np.stack([action_rng(seed, a).integers(1, grid_size - 1, size=(samples, 2)) for a in action_ids])
    positions = np.empty((len(action_ids), samples, MOVES_PER_ACTION + 1, 2), dtype=np.int64)
    positions[:, :, 0] = starts
    moves = macro_moves(action_ids)
    for j in range(MOVES_PER_ACTION):
        step = DIRECTION_DELTAS[moves[:, j]][:, None, :]
        proposed = positions[:, :, j] + step
        inside = ((proposed >= 1) & (proposed <= grid_size - 2)).all(axis=-1, keepdims=True)
        positions[:, :, j + 1] = np.where(inside, proposed, positions[:, :, j])
    return positions.astype(np.uint8)


def generate_datasets(config: GridDatasetConfig, seed: int, directory: Path, progress: bool = True, cache: DatasetCache | None = None) -> ActionDataset:
    chunk = partial(trajectories, grid_size=config.grid_size, samples=config.trajectories_per_action, seed=seed)
    return generate(directory, manifest(config, seed), chunk, workers=config.workers, progress=progress, cache=cache)
