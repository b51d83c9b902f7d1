"""Configuration of the CREATE environment and of its action datasets."""

from typing import Literal

from pydantic import NonNegativeInt, PositiveInt

from actgen.section import Section


class CreateDatasetConfig(Section):
    """The probe-ball experiment that shows what each tool does (reference §4)."""

    trajectories_per_action: PositiveInt = 1024
    """Samples per tool in the state dataset (`create-state`)."""
    video_trajectories_per_action: PositiveInt = 1024
    """Samples per tool in the video dataset (`create-video`, made only when `embedding_input` is "video")."""
    video_resolution: PositiveInt = 48
    chunk_actions: PositiveInt = 32
    """Tools per dataset file: the unit of progress and of resuming."""
    workers: PositiveInt = 2
    """Processes that generate chunks."""


class CreateConfig(Section):
    """Which CREATE task a run plays, what its policy observes, and its action datasets."""

    level: Literal["push", "navigate", "obstacle", "seesaw"] = "push"
    observation: Literal["image", "state"] = "image"
    """The last `frame_stack` 84 x 84 grayscale frames, or the compact state vector (for CPU-sized training)."""
    frame_stack: PositiveInt = 3
    state_tool_slots: NonNegativeInt = 8
    """How many of the most recently placed tools the state vector describes."""
    split: Literal["gran1", "full_clean"] = "gran1"
    """The reference split of the tools: by angle (`gran1`, the paper's default) or by type (`full_clean`)."""
    embedding_input: Literal["state", "video"] = "state"
    """Which action dataset the embedder learns from: state trajectories, or 48 x 48 grayscale videos."""
    dataset: CreateDatasetConfig = CreateDatasetConfig()
