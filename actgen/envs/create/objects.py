"""The building blocks of CREATE scenes: static segments, circles and polygons, and moving balls and boxes.

Materials and sizes are the original's (reference §1.4, §1.5, §2.1). pymunk multiplies the two
shapes' elasticities and frictions, and balls have 1 for both, so a surface's own values are the
effective ones.
"""

from __future__ import annotations

import math

import pymunk

from actgen.envs.create.world import Collision, Drawable, Layer, Point, Thing

SURFACE_ELASTICITY = 0.5
"""Floors, walls and level ramps."""
SURFACE_FRICTION = 1.0
LINE_THICKNESS = 2.0
"""Default drawn thickness of a segment, px; its pymunk radius is thickness // 2 (so 1 px lines are 0 wide)."""
BALL_RADIUS = 4.0
"""Target, marker, goal ball and probe (`GOAL_RADIUS`)."""
BALL_MASS = 10.0
BALL_ELASTICITY = 1.0
BALL_FRICTION = 1.0
BOX_FRICTION = 1.0
GOAL_RADIUS = 4.0
"""Circumradius of the goal star; pymunk collides its convex hull, a pentagon (reference §1.4)."""
GOAL_INNER_RADIUS = 2.0
"""Inner radius of the drawn star."""
STAR_POINTS = 5
SUBGOAL_RADIUS = 3.0


def static_body(position: Point) -> pymunk.Body:
    body = pymunk.Body(body_type=pymunk.Body.STATIC)
    body.position = position
    return body


def segment_radius(thickness: float) -> float:
    """The pymunk radius of a segment drawn `thickness` wide (the original's `thickness // 2`)."""
    return float(thickness // 2)


def rotated(point: Point, angle: float) -> Point:
    cos, sin = math.cos(angle), math.sin(angle)
    return point[0] * cos - point[1] * sin, point[0] * sin + point[1] * cos


def regular_polygon(sides: int, circumradius: float, angle: float) -> list[Point]:
    """Vertices at `angle + 2πk/sides` for k = 1..sides (the original's order)."""
    return [
        (circumradius * math.cos(angle + 2 * math.pi * k / sides), circumradius * math.sin(angle + 2 * math.pi * k / sides))
        for k in range(1, sides + 1)
    ]


def _material(
    shape: pymunk.Shape, elasticity: float, friction: float, sensor: bool = False, collision: Collision = Collision.DEFAULT
) -> pymunk.Shape:
    shape.elasticity = elasticity
    shape.friction = friction
    shape.sensor = sensor
    shape.collision_type = collision
    return shape


def static_segment(
    name: str,
    position: Point,
    length: float,
    angle: float,
    *,
    elasticity: float,
    friction: float = SURFACE_FRICTION,
    thickness: float = LINE_THICKNESS,
    color: str,
    layer: Layer = Layer.SCENERY,
    sensor: bool = False,
    collision: Collision = Collision.DEFAULT,
) -> Thing:
    """A straight static segment centred on `position` at `angle` (radians from +x)."""
    body = static_body(position)
    end = rotated((length / 2, 0.0), angle)
    start = (-end[0], -end[1])
    shape = _material(pymunk.Segment(body, start, end, segment_radius(thickness)), elasticity, friction, sensor, collision)
    return Thing(name, position, layer, [body], [shape], drawables=[Drawable("line", body, (start, end), color, thickness)])


def floor(position: Point, length: float, *, elasticity: float = SURFACE_ELASTICITY, color: str = "level", **options) -> Thing:
    """A horizontal level segment (`options`: friction, thickness)."""
    return static_segment("floor", position, length, 0.0, elasticity=elasticity, color=color, **options)


def wall(position: Point, length: float, *, elasticity: float = SURFACE_ELASTICITY, color: str = "level", **options) -> Thing:
    """A vertical level segment (`options`: friction, thickness)."""
    return static_segment("wall", position, length, math.pi / 2, elasticity=elasticity, color=color, **options)


def static_circle(name: str, position: Point, radius: float, *, elasticity: float, friction: float, color: str, layer: Layer = Layer.TOOL) -> Thing:
    body = static_body(position)
    shape = _material(pymunk.Circle(body, radius), elasticity, friction)
    return Thing(name, position, layer, [body], [shape], drawables=[Drawable("disc", body, ((0.0, 0.0),), color, radius)])


def static_polygon(
    name: str,
    position: Point,
    vertices: list[Point],
    *,
    elasticity: float = 0.0,
    friction: float = 0.0,
    color: str,
    layer: Layer = Layer.TOOL,
    sensor: bool = False,
    collision: Collision = Collision.DEFAULT,
) -> Thing:
    """A static convex polygon with `vertices` relative to `position`."""
    body = static_body(position)
    shape = _material(pymunk.Poly(body, vertices), elasticity, friction, sensor, collision)
    return Thing(name, position, layer, [body], [shape], drawables=[Drawable("polygon", body, tuple(vertices), color)])


def box_vertices(width: float, height: float, angle: float = 0.0) -> list[Point]:
    """The corners of a `width` x `height` rectangle centred on the origin, turned by `angle`."""
    half_w, half_h = width / 2, height / 2
    return [rotated(corner, angle) for corner in ((-half_w, -half_h), (half_w, -half_h), (half_w, half_h), (-half_w, half_h))]


def ball(
    name: str,
    position: Point,
    *,
    radius: float = BALL_RADIUS,
    mass: float = BALL_MASS,
    elasticity: float = BALL_ELASTICITY,
    friction: float = BALL_FRICTION,
    color: str,
) -> Thing:
    """A dynamic ball that mechanisms act on (collision type MOVING)."""
    body = pymunk.Body(mass, pymunk.moment_for_circle(mass, 0.0, radius))
    body.position = position
    shape = _material(pymunk.Circle(body, radius), elasticity, friction, collision=Collision.MOVING)
    return Thing(name, position, Layer.MOVER, [body], [shape], drawables=[Drawable("disc", body, ((0.0, 0.0),), color, radius)])


def box(position: Point, size: float, *, mass: float, elasticity: float, color: str = "box") -> Thing:
    """A dynamic axis-aligned square (a level's movable crate)."""
    body = pymunk.Body(mass, pymunk.moment_for_box(mass, (size, size)))
    body.position = position
    vertices = box_vertices(size, size)
    shape = _material(pymunk.Poly(body, vertices), elasticity, BOX_FRICTION, collision=Collision.MOVING)
    return Thing("box", position, Layer.MOVER, [body], [shape], drawables=[Drawable("polygon", body, tuple(vertices), color)])


def goal_star(position: Point) -> Thing:
    """The goal: a static sensor, a pentagon in pymunk and a five-pointed star on screen."""
    body = static_body(position)
    shape = _material(pymunk.Poly(body, regular_polygon(STAR_POINTS, GOAL_RADIUS, math.pi / 2)), 0.0, 0.0, sensor=True, collision=Collision.GOAL)
    star = tuple(
        rotated(((GOAL_RADIUS if k % 2 == 0 else GOAL_INNER_RADIUS), 0.0), math.pi / 2 + math.pi * k / STAR_POINTS)
        for k in range(2 * STAR_POINTS)
    )
    return Thing("goal", position, Layer.GOAL, [body], [shape], drawables=[Drawable("polygon", body, star, "goal")])


def subgoal(position: Point) -> Thing:
    """An intermediate goal: a static circular sensor that pays once when the right ball reaches it."""
    body = static_body(position)
    shape = _material(pymunk.Circle(body, SUBGOAL_RADIUS), 0.0, 0.0, sensor=True, collision=Collision.GOAL)
    return Thing("subgoal", position, Layer.GOAL, [body], [shape], drawables=[Drawable("disc", body, ((0.0, 0.0),), "subgoal", SUBGOAL_RADIUS)])
