"""Configuration of the stacking environment and of its action datasets (reference §6)."""

from typing import Literal

from pydantic import Field, NonNegativeInt

from actgen.section import Section


class SettleConfig(Section):
    """When the simulation counts as settled after a drop (reference §6.3)."""

    min_steps: int = Field(2, ge=0)
    """Physics steps always run after a drop."""
    max_steps: int = Field(300, ge=1)
    """Physics steps at most (3 s at the 0.01 s time step)."""
    speed_threshold: float = Field(0.05, gt=0)
    """Settled once every joint speed (m/s and rad/s) is below this ..."""
    still_steps: int = Field(3, ge=1)
    """... on this many consecutive steps."""


class StackingDatasetConfig(Section):
    """Pictures of each shape alone from random viewpoints (reference §6.4)."""

    image_size: int = Field(84, ge=8)
    views_per_shape: int = Field(1024, ge=1)
    chunk_actions: int = Field(4, ge=1)
    """Shapes per chunk file and per task of a worker (4 x 1024 views of 84 x 84 is 87 MB in memory)."""
    workers: int = Field(2, ge=1)
    """Spawned processes that render chunks (each creates its own OpenGL context)."""


class StackingConfig(Section):
    split_seed: NonNegativeInt = 0
    """Seed of the split by scale; fixed across run seeds, so that every run is tested on the same shapes."""
    observation: Literal["image", "state"] = "image"
    """84 x 84 grayscale frames from the fixed camera, or the poses of the shapes on the table (cheap)."""
    frame_stack: int = Field(4, ge=1)
    """Frames in an image observation (reference: 4)."""
    image_size: int = Field(84, ge=8)
    max_drops: int = Field(10, ge=1)
    """Steps in an episode, drops or repeats (the reference's episode length)."""
    settle: SettleConfig = SettleConfig()
    dataset: StackingDatasetConfig = StackingDatasetConfig()
