"""Configuration of the stacking environment and of its action datasets (reference §6)."""

from typing import Literal

from pydantic import Field, NonNegativeInt

from actgen.section import Section


class SettleConfig(Section):
    """How long the simulation runs after a drop (reference §6.3), and how it is stepped."""

    mode: Literal["fixed", "adaptive"] = "fixed"
    """"fixed": every drop runs `max_steps` physics steps, as every drop of the original did (its
    stop rule never fired: its parked shapes fell between its per-step re-pinnings, so some speed
    was always 0.098 m/s); "adaptive": stop by the rule below, on the dropped shapes' speeds."""
    engine: Literal["fast", "plain"] = "fast"
    """"fast": the shapes not dropped yet sleep out of the simulation (MuJoCo's sleeping islands) and
    a fixed settle runs in MuJoCo's own loop; "plain": every shape is simulated and every step is
    taken from Python. Same heights (tests/stacking/test_stacking_fast_path.py)."""
    min_steps: int = Field(2, ge=0)
    """Physics steps always run after a drop."""
    max_steps: int = Field(300, ge=1)
    """Physics steps at most (3 s at the 0.01 s time step)."""
    speed_threshold: float = Field(0.05, gt=0)
    """Settled once every joint speed (m/s and rad/s) is below this ..."""
    still_steps: int = Field(3, ge=1)
    """... on this many consecutive steps."""


class PhysicsConfig(Section):
    """The table scene's physics; the defaults are the original's (reference §6.2)."""

    rolling_friction: float = Field(0.25, ge=0)
    """Rolling friction of every shape (metres: the torque that resists rolling per unit normal force).
    At the original's 0.25 a ball of radius 0.37 m set on an equal ball 0.5 degrees off centre stays on
    it; at 0.005 it rolls off (docs/stacking.md gives the effect on the policies' heights)."""
    scene: Literal["original", "table"] = "original"
    """"original": the floor is an infinite plane at z = -0.5 (nothing falls off) with the original's
    invisible walls at x = -3 and y = -4; "table": a 4 x 2 m table on a room floor, no walls, so shapes
    can fall off and no longer count."""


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
    """Seed of the "by_scale" split; fixed across run seeds, so that every run is tested on the same shapes."""
    observation: Literal["image", "state"] = "image"
    """84 x 84 grayscale frames from the fixed camera, or the poses of the shapes on the table (cheap)."""
    frame_stack: int = Field(4, ge=1)
    """Frames in an image observation (reference: 4)."""
    image_size: int = Field(84, ge=8)
    max_drops: int = Field(10, ge=1)
    """Steps in an episode, drops or repeats (the reference's episode length)."""
    settle: SettleConfig = SettleConfig()
    physics: PhysicsConfig = PhysicsConfig()
    split: Literal["original", "by_scale"] = "original"
    """"original": the paper's `stack_rnd` split (405 train; its test half shuffled with RandomState(41)
    into 202 validation and 203 test, as its code does); "by_scale": seeded by `split_seed`, the held-out
    shapes halved type by type (405 / 200 / 205)."""
    dataset: StackingDatasetConfig = StackingDatasetConfig()
