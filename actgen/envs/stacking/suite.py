"""Shape stacking as actgen sees it: splits by scale, image datasets, ground-truth features, vectorised env."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np

from actgen.config import RunConfig
from actgen.datasets import ActionDataset, dataset_cache
from actgen.embedding.codecs import PictureCodec, SampleCodec, frame_statistics
from actgen.embedding.quality import parameter_and_type_quality
from actgen.embedding.train import check_batches_fit
from actgen.envs.action_sets import ActionSetSampler
from actgen.envs.gym_vector import GymListVectorEnv
from actgen.envs.spec import ActionHead
from actgen.envs.stacking import shapes
from actgen.envs.stacking import datasets
from actgen.envs.stacking.config import StackingConfig
from actgen.envs.stacking.env import StackingEnv, observation_space
from actgen.envs.stacking.shapes import NUM_SHAPES, SHAPE_TYPES
from actgen.envs.suite import EnvSuite
from actgen.runs import RunDir
from actgen.splits import Splits, reference_splits

DATASET_DIR = "stacking-images"


def scale_splits(seed: int) -> Splits:
    """Half of each type's scales (rounded up, as the original `rnd` split) train; the rest, every
    rotation of the other scales, is shuffled and halved, type by type, into validation and test."""
    rng = np.random.default_rng(seed)
    scale_of = np.array([s.scale_index for s in shapes.all_shapes()])
    type_of = np.array([s.type_index for s in shapes.all_shapes()])
    train, val, test = [], [], []
    for type_index, shape_type in enumerate(SHAPE_TYPES):
        order = rng.permutation(shape_type.scales)
        train_scales = order[: (shape_type.scales + 1) // 2]
        of_type = type_of == type_index
        train.append(np.flatnonzero(of_type & np.isin(scale_of, train_scales)))
        held_out = rng.permutation(np.flatnonzero(of_type & ~np.isin(scale_of, train_scales)))
        val.append(held_out[: len(held_out) // 2])
        test.append(held_out[len(held_out) // 2 :])
    return Splits(*(np.sort(np.concatenate(part)).astype(np.int64) for part in (train, val, test)))


def original_splits() -> Splits:
    """The paper's `stack_rnd` split in this module's ids (validation and test as its code halves its test list)."""
    reference = reference_splits("stack_rnd")
    ours = shapes.original_ids_to_ours()
    return Splits(train=np.sort(ours[reference.train]), val=np.sort(ours[reference.val]), test=np.sort(ours[reference.test]))


def make_env(config: StackingConfig, sampler: ActionSetSampler | None = None, render_mode: str | None = None) -> StackingEnv:
    """A `StackingEnv` with the settings of `config`."""
    return StackingEnv(
        action_sampler=sampler,
        observation=config.observation,
        frame_stack=config.frame_stack,
        image_size=config.image_size,
        max_drops=config.max_drops,
        settle=config.settle,
        physics=config.physics,
        render_mode=render_mode,
    )


def gym_action(choice: int, params: np.ndarray | None) -> dict[str, np.ndarray | int]:
    """A `VectorEnv` choice (index into the set, or the set size for stop) and x as a `StackingEnv` action."""
    x = np.zeros(1, dtype=np.float32) if params is None else np.asarray(params, dtype=np.float32).reshape(1)
    return {"index": int(choice), "x": x}


class StackingSuite(EnvSuite):
    name = "stacking"
    metric = "height"
    num_actions = NUM_SHAPES
    head = ActionHead(param_dim=1, stop_choice=True, params_may_depend_on_choice=True)
    """The chosen shape's drop x, or the stop choice (one past the set) that ends the episode."""

    def observation_space(self, run: RunConfig) -> gym.spaces.Box:
        config = run.stacking
        return observation_space(config.observation, config.frame_stack, config.image_size, config.max_drops)

    def observed_actions(self, run: RunConfig) -> int:
        return run.stacking.max_drops if run.stacking.observation == "state" else 0

    def splits(self, run: RunConfig) -> Splits:
        if run.stacking.split == "original":
            return original_splits()
        return scale_splits(run.stacking.split_seed)

    def has_learned_embedder(self, run: RunConfig) -> bool:
        return True

    def check(self, run: RunConfig) -> None:
        super().check(run)
        if run.embedding.learned:
            check_batches_fit(run.embedding, train_actions=len(self.splits(run).train), samples_per_action=run.stacking.dataset.views_per_shape)

    def sample_codec(self, run: RunConfig, dataset: ActionDataset, train_ids: np.ndarray) -> SampleCodec:
        channels, size, _ = dataset.manifest.sample_shape
        return PictureCodec(channels, size, frame_statistics(dataset.samples(shape_id) for shape_id in train_ids))

    def embedding_quality(self, run: RunConfig, vectors: np.ndarray, splits: Splits) -> dict[str, float]:
        """Linear probes to each shape's type (one-hot), scale and angle, and nearest-neighbour
        type agreement, on test shapes against training shapes."""
        every = shapes.all_shapes()
        types = np.array([s.type_index for s in every], dtype=np.int64)
        parameters = {
            "type": np.eye(len(SHAPE_TYPES))[types],
            "scale": np.array([s.scale for s in every]),
            "angle": np.array([s.angle for s in every]),
        }
        return parameter_and_type_quality(vectors, parameters, types, splits.train, splits.test)

    def generate_datasets(self, run: RunConfig, run_dir: Path, progress: bool = True) -> None:
        datasets.generate_datasets(run.stacking.dataset, run.seed, self._dataset_dir(run_dir), progress, dataset_cache(__package__))

    def dataset(self, run: RunConfig, run_dir: Path) -> ActionDataset:
        return ActionDataset(self._dataset_dir(run_dir))

    def ground_truth_features(self, run: RunConfig) -> np.ndarray:
        return shapes.ground_truth_features()

    def make_vector_env(self, run: RunConfig, num_envs: int, sampler: ActionSetSampler) -> GymListVectorEnv:
        envs = [make_env(run.stacking, sampler) for _ in range(num_envs)]
        return GymListVectorEnv(envs, to_gym_action=gym_action, head=self.head)

    @staticmethod
    def _dataset_dir(run_dir: Path) -> Path:
        return RunDir(run_dir).datasets(DATASET_DIR)


SUITE = StackingSuite()
