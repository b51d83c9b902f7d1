"""The CREATE world: a pymunk 7 space in the original's units, with its collision roles.

The world is the original's 84 x 84 pixel screen, y up (reference §1.1): every length, radius,
force and velocity is in those pixel units, and positions given in [-1, 1]² (the agent's and
the level files') map to pixels as px = 42 (n + 1). Objects are `Thing`s (bodies, shapes and
joints, plus what to draw); mechanisms act on moving objects through `Behaviour`s, called from
pymunk's collision callbacks (`Space.on_collision`, pymunk 7's replacement of the original's
`add_collision_handler`, reference §7.1).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum
from typing import ClassVar, Literal

import pymunk

WORLD_SIZE = 84.0
"""Pixels on a side: the screen is the world (reference §1.1)."""
HALF_SIZE = WORLD_SIZE / 2
GRAVITY = (0.0, -2.0)
"""px/s² (`CreateGameSettings.gravity`, reference §1.2)."""
TIME_STEP = 1.0 / 30.0
"""Seconds per physics step (1 / fps with fps = 30)."""
SUBSTEPS_PER_ACTION = 40
"""Physics steps per agent action (`large_steps`): 1.33 s of simulated time."""
SLEEP_TIME_THRESHOLD = 0.3
"""Seconds a body must idle before it sleeps (the idle speed stays pymunk's default, g * dt)."""

Point = tuple[float, float]


class Collision(IntEnum):
    """Collision types, numbered as in the original (reference §1.3)."""

    DEFAULT = 0
    MOVING = 1
    """Every dynamic object a mechanism acts on: target, marker, probe and level balls, boxes."""
    CANNON = 2
    FAN = 3
    BELT = 4
    FUNNEL = 5
    BUCKET = 6
    ROLLING_FRICTION = 10
    """Shapes whose friction above 1 damps the spin (and speed) of balls rolling on them."""
    GOAL = 15


class Layer(IntEnum):
    """Drawing order, back to front."""

    SCENERY = 0
    TOOL = 1
    GOAL = 2
    MOVER = 3


def to_world(point) -> Point:
    """A point in [-1, 1]² as world pixels."""
    return (float(point[0]) + 1.0) * HALF_SIZE, (float(point[1]) + 1.0) * HALF_SIZE


def to_normalized(point) -> Point:
    """World pixels as a point in [-1, 1]² (the inside of the screen)."""
    return float(point[0]) / HALF_SIZE - 1.0, float(point[1]) / HALF_SIZE - 1.0


def inside_screen(point) -> bool:
    """Whether a world point lies strictly inside the screen, (0, 84)²."""
    return 0.0 < point[0] < WORLD_SIZE and 0.0 < point[1] < WORLD_SIZE


@dataclass(frozen=True)
class Drawable:
    """One drawing primitive, in the local coordinates of a body (it moves with the body)."""

    kind: Literal["disc", "line", "polygon"]
    body: pymunk.Body
    points: tuple[Point, ...]
    """The disc's centre, the line's two ends, or the polygon's vertices."""
    color: str
    """A name in the renderer's palette."""
    size: float = 0.0
    """Disc radius or line width, px."""


class Behaviour:
    """What a mechanism does to a moving object that touches one of its shapes.

    Subclasses set the collision type of their shapes, name the callback phases they use, and
    implement those; each phase gets the moving shape, the pymunk arbiter and the space. A
    behaviour that moves a ball does it in a post-step callback: moved during collision
    detection, the ball would still get this step's contact impulses from where it was.
    """

    collision_type: ClassVar[Collision]
    phases: ClassVar[tuple[str, ...]]

    def begin(self, mover: pymunk.Shape, arbiter: pymunk.Arbiter, space: pymunk.Space) -> None:
        raise NotImplementedError

    def pre_solve(self, mover: pymunk.Shape, arbiter: pymunk.Arbiter, space: pymunk.Space) -> None:
        raise NotImplementedError

    def post_solve(self, mover: pymunk.Shape, arbiter: pymunk.Arbiter, space: pymunk.Space) -> None:
        raise NotImplementedError


@dataclass(eq=False)
class Thing:
    """One object of a scene: what it is made of in pymunk and how it looks."""

    name: str
    position: Point
    """World px: where it was placed (a tool's placement point, a see-saw's pivot)."""
    layer: Layer
    bodies: list[pymunk.Body] = field(default_factory=list)
    """Its bodies (static ones too: pymunk 7 needs a shape's body in the space before the shape)."""
    shapes: list[pymunk.Shape] = field(default_factory=list)
    constraints: list[pymunk.Constraint] = field(default_factory=list)
    drawables: list[Drawable] = field(default_factory=list)
    behaviours: dict[pymunk.Shape, Behaviour] = field(default_factory=dict)

    @property
    def body(self) -> pymunk.Body:
        """The body that moves (the last one added: a plank, a ball)."""
        return self.bodies[-1]


class ContactFlag:
    """Set once two watched shapes have begun touching (at any physics step)."""

    def __init__(self) -> None:
        self.touched = False


class World:
    """A pymunk space with the original's settings, and the things in it."""

    def __init__(self) -> None:
        self.space = pymunk.Space()
        self.space.gravity = GRAVITY
        self.space.sleep_time_threshold = SLEEP_TIME_THRESHOLD
        self.things: list[Thing] = []
        self._behaviours: dict[pymunk.Shape, Behaviour] = {}
        self._handled: set[Collision] = set()
        self._watches: dict[frozenset[pymunk.Shape], ContactFlag] = {}
        self.space.on_collision(None, None, begin=self._note_contact)

    def add(self, thing: Thing) -> None:
        self.space.add(*thing.bodies, *thing.shapes, *thing.constraints)
        for shape, behaviour in thing.behaviours.items():
            self._handle(type(behaviour))
            self._behaviours[shape] = behaviour
        self.things.append(thing)

    def remove(self, thing: Thing) -> None:
        self.space.remove(*thing.constraints, *thing.shapes, *thing.bodies)
        for shape in thing.behaviours:
            del self._behaviours[shape]
        self._watches = {pair: flag for pair, flag in self._watches.items() if pair.isdisjoint(thing.shapes)}
        self.things.remove(thing)

    def overlaps(self, thing: Thing) -> bool:
        """Whether any shape of `thing` (not yet added) touches a shape already in the world."""
        return any(self.space.shape_query(shape) for shape in thing.shapes)

    def touching(self, shape: pymunk.Shape, other: pymunk.Shape) -> bool:
        """Whether two shapes in the world overlap now.

        (A space query: pymunk 7.3's `Shape.shapes_collide` fails an assertion on shapes that do not touch.)
        """
        return any(hit.shape is other for hit in self.space.shape_query(shape))

    def watch(self, first: pymunk.Shape, second: pymunk.Shape) -> ContactFlag:
        """A flag that is set when `first` and `second` begin to touch."""
        return self._watches.setdefault(frozenset((first, second)), ContactFlag())

    def advance(self, steps: int = SUBSTEPS_PER_ACTION) -> None:
        for _ in range(steps):
            self.space.step(TIME_STEP)

    def _note_contact(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data) -> None:
        if self._watches:
            flag = self._watches.get(frozenset(arbiter.shapes))
            if flag is not None:
                flag.touched = True

    def _handle(self, behaviour: type[Behaviour]) -> None:
        """Route the collisions of moving objects with `behaviour`'s shapes to it (once per type)."""
        if behaviour.collision_type in self._handled:
            return
        self._handled.add(behaviour.collision_type)
        callbacks = {phase: self._dispatcher(phase) for phase in behaviour.phases}
        self.space.on_collision(Collision.MOVING, behaviour.collision_type, **callbacks)

    def _dispatcher(self, phase: str):
        behaviours = self._behaviours

        def dispatch(arbiter: pymunk.Arbiter, space: pymunk.Space, data) -> None:
            mover, shape = arbiter.shapes
            behaviour = behaviours.get(shape)
            if behaviour is not None:
                getattr(behaviour, phase)(mover, arbiter, space)

        return dispatch

