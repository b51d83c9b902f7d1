"""CREATE as actgen sees it: splits, datasets, ground-truth features, vectorised env."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np

from actgen.config import RunConfig
from actgen.datasets import ActionDataset, dataset_cache
from actgen.embedding.codecs import GaussianFeatures, MaskedVideoCodec, SampleCodec, frame_statistics
from actgen.embedding.networks import SMALLEST_MAP
from actgen.embedding.quality import parameter_and_type_quality
from actgen.embedding.train import check_batches_fit
from actgen.envs.action_sets import ActionSetSampler
from actgen.envs.create import datasets
from actgen.envs.create.catalog import FEATURE_PARAMETERS, NUM_TOOLS, TOOL_TYPES, ground_truth_features, tool_type_ids
from actgen.envs.create.env import CreateEnv, gym_action, observation_space
from actgen.envs.create.levels import load_level
from actgen.envs.gym_vector import GymListVectorEnv
from actgen.envs.spec import ActionHead
from actgen.envs.suite import EnvSuite
from actgen.errors import UserError
from actgen.runs import RunDir
from actgen.splits import Splits, reference_splits

STATE_SCALE_FLOOR = 1e-3
"""Added to each state feature's standard deviation, so a constant feature does not divide by zero."""


class CreateSuite(EnvSuite):
    name = "create"
    metric = "success"
    num_actions = NUM_TOOLS
    head = ActionHead(param_dim=2, params_may_depend_on_choice=True)
    """The continuous part of an action: the (x, y) placement of the chosen tool."""

    def observation_space(self, run: RunConfig) -> gym.spaces.Box:
        config = run.create
        return observation_space(load_level(config.level), config.observation, config.frame_stack, config.state_tool_slots)

    def observed_actions(self, run: RunConfig) -> int:
        return run.create.state_tool_slots if run.create.observation == "state" else 0

    def has_learned_embedder(self, run: RunConfig) -> bool:
        return True

    def check(self, run: RunConfig) -> None:
        super().check(run)
        if not run.embedding.learned:
            return
        config = run.create.dataset
        samples = config.trajectories_per_action
        if run.create.embedding_input == "video":
            samples = config.video_trajectories_per_action
            if config.video_resolution <= SMALLEST_MAP:
                raise UserError(f"create.dataset.video_resolution = {config.video_resolution} is too small for the video embedder; use more than {SMALLEST_MAP}")
        check_batches_fit(run.embedding, train_actions=len(self.splits(run).train), samples_per_action=samples)

    def splits(self, run: RunConfig) -> Splits:
        return reference_splits(f"create_{run.create.split}")

    def generate_datasets(self, run: RunConfig, run_dir: Path, progress: bool = True) -> None:
        config, cache = run.create.dataset, dataset_cache(__package__)
        datasets.generate_state_dataset(config, run.seed, self._dataset_dir(run_dir, "state"), progress, cache)
        if run.create.embedding_input == "video":
            datasets.generate_video_dataset(config, run.seed, self._dataset_dir(run_dir, "video"), progress, cache)

    def dataset(self, run: RunConfig, run_dir: Path) -> ActionDataset:
        return ActionDataset(self._dataset_dir(run_dir, run.create.embedding_input))

    def sample_codec(self, run: RunConfig, dataset: ActionDataset, train_ids: np.ndarray) -> SampleCodec:
        if run.create.embedding_input == "video":
            _, channels, size, _ = dataset.manifest.sample_shape
            return MaskedVideoCodec(channels, size, frame_statistics(dataset.samples(tool) for tool in train_ids))
        states = dataset.gather(train_ids).reshape(-1, dataset.manifest.sample_shape[-1])
        return GaussianFeatures(offset=states.mean(axis=0), scale=states.std(axis=0) + STATE_SCALE_FLOOR)

    def embedding_quality(self, run: RunConfig, vectors: np.ndarray, splits: Splits) -> dict[str, float]:
        """A linear probe to the tools' standardised parameters (all together, and each alone) and
        nearest-neighbour type agreement, on test tools against training tools (under the
        `full_clean` split no test tool shares a type with a training tool, so that agreement is 0)."""
        parameters = ground_truth_features()[:, len(TOOL_TYPES) :]
        named = {"parameters": parameters, **{name: parameters[:, column] for column, name in enumerate(FEATURE_PARAMETERS)}}
        return parameter_and_type_quality(vectors, named, tool_type_ids(), splits.train, splits.test)

    def ground_truth_features(self, run: RunConfig) -> np.ndarray:
        return ground_truth_features().copy()

    def make_vector_env(self, run: RunConfig, num_envs: int, sampler: ActionSetSampler) -> GymListVectorEnv:
        config = run.create
        envs = [
            CreateEnv(config.level, sampler, observation=config.observation, frame_stack=config.frame_stack, state_tool_slots=config.state_tool_slots)
            for _ in range(num_envs)
        ]
        return GymListVectorEnv(envs, to_gym_action=gym_action, head=self.head)

    @staticmethod
    def _dataset_dir(run_dir: Path, kind: str) -> Path:
        return RunDir(run_dir).datasets(f"create-{kind}")


SUITE = CreateSuite()
