"""Configuration of the grid world and of its action datasets (spec: gridworld.md)."""

from typing import Literal

from pydantic import Field, PositiveFloat, PositiveInt

from actgen.section import Section

LARGEST_DATASET_GRID = 256
"""Dataset positions are stored as uint8, so no coordinate may exceed 255."""


class GridDatasetConfig(Section):
    """The empty-grid experiment that shows what each macro-action does."""

    grid_size: int = Field(80, ge=3, le=LARGEST_DATASET_GRID)
    """Side of the empty grid, border walls included (3 is the smallest with a free cell)."""
    trajectories_per_action: int = Field(1024, ge=1)
    chunk_actions: int = Field(64, ge=1)
    workers: int = Field(1, ge=1)
    """Processes that generate chunks (the grid world is fast enough for one)."""


class GridworldConfig(Section):
    split: Literal["reference", "random"] = "reference"
    """The paper's split of the actions (512 / 256 / 256), or a random one seeded by the run."""
    max_steps: PositiveInt = 50
    """Primitive moves before the episode is truncated (10 macro-actions)."""
    encoding: Literal["onehot", "xy", "displacement", "moves"] = "onehot"
    """How the embedder sees a trajectory: two 80-way one-hots per state, raw (x, y), (x, y) less
    the start, or each step's change of (x, y) from the step before."""
    xy_cells_per_unit: PositiveFloat | None = None
    """With `encoding = "xy"`: cells per unit of the embedder's input, the cells centred on the
    grid's middle (None: half the grid, so that the input spans [-1, 1])."""
    dataset: GridDatasetConfig = GridDatasetConfig()
