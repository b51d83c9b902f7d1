"""What actgen needs from an environment: an `EnvSuite`, found by name in the registry.

Each environment provides one `EnvSuite`: what its policy sees and emits (`spec`), its actions and
their splits, how its action datasets are made and read, its ground-truth action features, and its
vectorised env. Suites are imported only when asked for, so that using the grid world never imports
MuJoCo.
"""

from __future__ import annotations

import importlib
from abc import ABC, abstractmethod
from pathlib import Path
from typing import TYPE_CHECKING

import gymnasium as gym
import numpy as np

from actgen.envs.action_sets import ActionSetSampler, training_sampler
from actgen.envs.registry import ENVS
from actgen.envs.spec import ActionHead, EnvSpec
from actgen.envs.vector import VectorEnv
from actgen.errors import UserError
from actgen.splits import Splits

if TYPE_CHECKING:
    from actgen.config import RunConfig
    from actgen.datasets import ActionDataset
    from actgen.embedding.codecs import SampleCodec
    from actgen.embedding.table import EmbeddingTable


class EnvSuite(ABC):
    name: str
    metric: str
    """What `score` measures: "success", "ctr" or "height"."""
    num_actions: int
    head: ActionHead = ActionHead()
    """What a decision holds besides the choice (parameters, a stop choice)."""

    def spec(self, run: RunConfig) -> EnvSpec:
        """What the policy sees and emits in this env as `run` configures it."""
        return EnvSpec(self.name, self.metric, self.num_actions, self.observation_space(run), self.head,
                       self.training_set_size(run), run.sampling.eval_set_size, self.observed_actions(run))

    def training_set_size(self, run: RunConfig) -> int:
        """Available actions in a training episode: the fixed set's under "fixed" sampling."""
        if run.sampling.mode != "fixed":
            return run.sampling.set_size
        return run.sampling.fixed_set_size or len(self.splits(run).train)

    def observed_actions(self, run: RunConfig) -> int:
        """How many action ids end each observation (`EnvSpec.observed_actions`)."""
        return 0

    @abstractmethod
    def observation_space(self, run: RunConfig) -> gym.spaces.Box:
        """One env's observation space, known without building an env."""

    @abstractmethod
    def splits(self, run: RunConfig) -> Splits:
        """The train / validation / test split of the actions (the reference split by default)."""

    @abstractmethod
    def generate_datasets(self, run: RunConfig, run_dir: Path, progress: bool = True) -> None:
        """Write (or finish) the action datasets under `run_dir / "datasets"`."""

    @abstractmethod
    def dataset(self, run: RunConfig, run_dir: Path) -> ActionDataset:
        """The action dataset the embedder learns from (complete; `generate_datasets` first)."""

    @abstractmethod
    def ground_truth_features(self, run: RunConfig) -> np.ndarray:
        """Hand-made features of every action, float32 [num_actions, d] (a baseline embedding)."""

    @abstractmethod
    def make_vector_env(self, run: RunConfig, num_envs: int, sampler: ActionSetSampler) -> VectorEnv:
        """`num_envs` environments whose episodes draw their action sets from `sampler`."""

    def make_training_env(self, run: RunConfig, table: EmbeddingTable, num_envs: int) -> VectorEnv:
        """`num_envs` environments whose episodes draw their sets from the training actions, as `run.sampling` says."""
        train = table.splits.train
        sampler = training_sampler(run.sampling, train, table.cluster[train])
        return self.make_vector_env(run, num_envs, sampler)

    def has_learned_embedder(self, run: RunConfig) -> bool:
        """Whether a learned embedder (`sample_codec`) reads the action data `run` configures."""
        return False

    def check(self, run: RunConfig) -> None:
        """Refuse at once, in one line, a run that cannot work in this env, before anything is built."""
        if run.embedding.learned and not self.has_learned_embedder(run):
            raise UserError(f"{self.name} has no learned action embedder; use --set embedding.method=ground_truth")
        train_actions = len(self.splits(run).train)
        if run.sampling.mode == "fixed" and run.sampling.fixed_set_size > train_actions:
            raise UserError(f"sampling.fixed_set_size = {run.sampling.fixed_set_size} is more than the {train_actions} training actions")

    def sample_codec(self, run: RunConfig, dataset: ActionDataset, train_ids: np.ndarray) -> SampleCodec:
        """How the learned embedders read this env's dataset samples (any statistics it needs
        come from the training actions only); only where `has_learned_embedder`."""
        raise NotImplementedError(f"{self.name} has no learned action embedder")

    def embedding_quality(self, run: RunConfig, vectors: np.ndarray, splits: Splits) -> dict[str, float]:
        """Figures of how well `vectors` describe the actions, on test actions; by default the R²
        of a linear probe from the embeddings to the ground-truth features."""
        from actgen.embedding.quality import linear_probe_r2

        features = self.ground_truth_features(run)
        return {"probe_r2_test": linear_probe_r2(vectors, features, splits.train, splits.test)}


def get_suite(name: str) -> EnvSuite:
    if name not in ENVS:
        raise UserError(f"unknown env {name!r}; choose one of: {', '.join(ENVS)}")
    module, _, attribute = ENVS[name].suite.partition(":")
    return getattr(importlib.import_module(module), attribute)
