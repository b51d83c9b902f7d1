"""CREATE levels: their data format (`actgen/data/create/levels/*.json`) and building a scene from one.

A level file lists the target, the goal, the marker ball (in "marker" levels, where a falling
marker must knock the target towards the goal) and the scenery, all positioned in [-1, 1]². Noise
groups name a uniform per-axis offset, drawn once per episode and shared by every object that
names the group (the original's `rnd` map, reference §3.1). Numbers are plain numbers: the
original's expression strings were evaluated once when the files were converted (see the
README beside them).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cache
from importlib import resources
from typing import Annotated, Literal

import numpy as np
from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    model_validator,
)

from actgen.envs.create import objects
from actgen.envs.create.objects import (
    BALL_MASS,
    BALL_RADIUS,
    LINE_THICKNESS,
    SURFACE_ELASTICITY,
    SURFACE_FRICTION,
)
from actgen.envs.create.render import PALETTE
from actgen.envs.create.tools import hinge
from actgen.envs.create.world import Layer, Thing, World, to_world
from actgen.errors import UserError

LEVELS = ("push", "navigate", "obstacle", "seesaw")

Vector = tuple[float, float]


def _known_color(name: str) -> str:
    if name not in PALETTE:
        raise ValueError(f"unknown colour {name!r}; choose one of: {', '.join(PALETTE)}")
    return name


ColorName = Annotated[str, AfterValidator(_known_color)]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Placed(_Model):
    position: Vector
    noise: str | None = None
    """The noise group whose offset moves this object each episode."""


class Segment(Placed):
    length: float
    thickness: float = LINE_THICKNESS
    elasticity: float = SURFACE_ELASTICITY
    friction: float = SURFACE_FRICTION
    color: ColorName = "level"


class Floor(Segment):
    kind: Literal["floor"]


class Wall(Segment):
    kind: Literal["wall"]


class Ramp(Segment):
    kind: Literal["ramp"]
    angle_deg: float


class Ball(Placed):
    kind: Literal["ball"]
    radius: float = BALL_RADIUS
    mass: float = BALL_MASS
    elasticity: float = objects.BALL_ELASTICITY
    color: ColorName


class Box(Placed):
    kind: Literal["box"]
    size: float
    mass: float
    elasticity: float


class SeeSaw(Placed):
    kind: Literal["see_saw"]
    length: float
    on_left: bool
    ball_mass: float
    max_angle_deg: float
    friction: float = 1.0


SceneryObject = Annotated[Floor | Wall | Ramp | Ball | Box | SeeSaw, Field(discriminator="kind")]


class Noise(_Model):
    low: Vector
    high: Vector


class Target(Placed):
    radius: float = BALL_RADIUS


class Level(_Model):
    name: str
    max_steps: int
    """Agent actions per episode before it is truncated."""
    target: Target
    goal: Placed
    marker: Placed | None = None
    scenery: list[SceneryObject]
    noise: dict[str, Noise] = {}
    target_subgoals: list[Vector] = []
    marker_subgoals: list[Vector] = []
    target_reward: float = 1.0
    """Paid once when the target first moves (marker levels)."""
    subgoal_reward: float = 2.0
    marker_must_hit: bool = False
    """Whether the target counts as hit only once the marker has touched it."""

    @model_validator(mode="after")
    def _noise_groups_exist(self) -> Level:
        named = [self.target.noise, self.goal.noise, self.marker and self.marker.noise, *(item.noise for item in self.scenery)]
        unknown = {name for name in named if name and name not in self.noise}
        if unknown:
            raise ValueError(f"unknown noise groups {sorted(unknown)}")
        return self


@cache
def load_level(name: str) -> Level:
    """The level called `name` (one of LEVELS), from the package data."""
    if name not in LEVELS:
        raise UserError(f"unknown CREATE level {name!r}; choose one of: {', '.join(LEVELS)}")
    path = resources.files("actgen.data").joinpath("create", "levels", f"{name}.json")
    try:
        return Level.model_validate_json(path.read_text())
    except ValidationError as error:
        raise UserError(f"bad level file {path}: {error.errors()[0]['msg']}") from None


@dataclass
class Scene:
    """One episode's world and the roles of the objects in it."""

    world: World
    target: Thing
    goal: Thing
    marker: Thing | None
    movers: list[Thing]
    """Every moving object, target and marker first: what motion and the state vector follow."""
    target_subgoals: list[Thing] = field(default_factory=list)
    marker_subgoals: list[Thing] = field(default_factory=list)


def mover_count(level: Level) -> int:
    """How many movers the level's scenes have (`Scene.movers`): the target, the marker, balls and boxes."""
    return 1 + (level.marker is not None) + sum(isinstance(item, Ball | Box) for item in level.scenery)


def build_scene(level: Level, rng: np.random.Generator) -> Scene:
    """The level's world, its noisy positions drawn from `rng`."""
    offsets = {name: rng.uniform(noise.low, noise.high) for name, noise in level.noise.items()}

    def where(item: Placed) -> tuple[float, float]:
        offset = offsets[item.noise] if item.noise else (0.0, 0.0)
        return to_world((item.position[0] + offset[0], item.position[1] + offset[1]))

    world = World()
    scenery = [_scenery(item, where(item)) for item in level.scenery]
    target = objects.ball("target", where(level.target), radius=level.target.radius, color="target")
    goal = objects.goal_star(where(level.goal))
    marker = objects.ball("marker", where(level.marker), color="marker") if level.marker else None
    scene = Scene(
        world=world,
        target=target,
        goal=goal,
        marker=marker,
        movers=[target, *([marker] if marker else []), *(thing for thing in scenery if thing.layer == Layer.MOVER)],
        target_subgoals=[objects.subgoal(to_world(point)) for point in level.target_subgoals],
        marker_subgoals=[objects.subgoal(to_world(point)) for point in level.marker_subgoals],
    )
    for thing in (*scenery, goal, *scene.target_subgoals, *scene.marker_subgoals, target, *([marker] if marker else [])):
        world.add(thing)
    return scene


def _scenery(item: SceneryObject, position: tuple[float, float]) -> Thing:
    if isinstance(item, Floor):
        return objects.floor(position, item.length, thickness=item.thickness, color=item.color, elasticity=item.elasticity, friction=item.friction)
    if isinstance(item, Wall):
        return objects.wall(position, item.length, thickness=item.thickness, color=item.color, elasticity=item.elasticity, friction=item.friction)
    if isinstance(item, Ramp):
        angle = math.radians(item.angle_deg)
        return objects.static_segment(
            "ramp", position, item.length, angle, elasticity=item.elasticity, friction=item.friction, thickness=item.thickness, color=item.color
        )
    if isinstance(item, Ball):
        return objects.ball("ball", position, radius=item.radius, mass=item.mass, elasticity=item.elasticity, color=item.color)
    if isinstance(item, Box):
        return objects.box(position, item.size, mass=item.mass, elasticity=item.elasticity)
    weight = (item.ball_mass, item.on_left)
    return hinge(position, item.length, item.friction, max_angle=math.radians(item.max_angle_deg), weight=weight, name="see_saw", layer=Layer.SCENERY)
