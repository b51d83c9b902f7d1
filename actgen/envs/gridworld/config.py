"""Configuration of the grid world and of its action datasets (spec: gridworld.md)."""

from typing import Literal

from actgen.section import Section


class GridDatasetConfig(Section):
    """The empty-grid experiment that shows what each macro-action does."""

    grid_size: int = 80
    trajectories_per_action: int = 1024
    chunk_actions: int = 64
    workers: int = 1
    """Processes that generate chunks (the grid world is fast enough for one)."""


class GridworldConfig(Section):
    split: Literal["reference", "random"] = "reference"
    """The paper's split of the actions (512 / 256 / 256), or a random one seeded by the run."""
    max_steps: int = 50
    """Primitive moves before the episode is truncated (10 macro-actions)."""
    encoding: Literal["onehot", "xy"] = "onehot"
    """How the embedder sees a trajectory: two 80-way one-hots per state, or raw (x, y)."""
    dataset: GridDatasetConfig = GridDatasetConfig()
