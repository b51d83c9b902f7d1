"""CREATE as actgen sees it: splits, datasets, ground-truth features, vectorised env."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from actgen.config import RunConfig
from actgen.envs.action_sets import ActionSetSampler
from actgen.envs.create.catalog import NUM_TOOLS, ground_truth_features
from actgen.envs.create.env import CreateEnv, gym_action
from actgen.envs.create.splits import create_splits
from actgen.envs.gym_vector import GymListVectorEnv
from actgen.envs.suite import EnvSuite
from actgen.probes import create as probes
from actgen.probes.store import ActionDataset
from actgen.splits import Splits

PLACEMENT_DIM = 2
"""The continuous part of an action: the (x, y) placement."""


class CreateSuite(EnvSuite):
    name = "create"
    metric = "success"
    num_actions = NUM_TOOLS

    def splits(self, run: RunConfig) -> Splits:
        return create_splits(run.create.split)

    def generate_datasets(self, run: RunConfig, run_dir: Path, progress: bool = True) -> None:
        config = run.create.dataset
        probes.generate_state_dataset(config, run.seed, self._dataset_dir(run_dir, "state"), progress)
        if run.create.embedding_input == "video":
            probes.generate_video_dataset(config, run.seed, self._dataset_dir(run_dir, "video"), progress)

    def dataset(self, run: RunConfig, run_dir: Path) -> ActionDataset:
        return ActionDataset(self._dataset_dir(run_dir, run.create.embedding_input))

    def ground_truth_features(self, run: RunConfig) -> np.ndarray:
        return ground_truth_features().copy()

    def make_vector_env(self, run: RunConfig, num_envs: int, sampler: ActionSetSampler) -> GymListVectorEnv:
        config = run.create
        envs = [
            CreateEnv(config.level, sampler, observation=config.observation, frame_stack=config.frame_stack, state_tool_slots=config.state_tool_slots)
            for _ in range(num_envs)
        ]
        return GymListVectorEnv(envs, to_gym_action=gym_action, param_dim=PLACEMENT_DIM)

    @staticmethod
    def _dataset_dir(run_dir: Path, kind: str) -> Path:
        return Path(run_dir) / "datasets" / f"create-{kind}"


SUITE = CreateSuite()
