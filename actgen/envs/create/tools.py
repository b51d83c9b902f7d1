"""Building the placeable tools, and the mechanisms that act on moving objects.

Geometry and behaviour follow the original (reference §2.2). Where the original has a plain bug
this module does what was meant, and says so (docs/create.md lists every such choice):

- the cannon's box is 10 x 7.3 px turned by the tool angle (the original passed its constructor
  arguments in the wrong order: a 7.3 x 10 box at 10 rad), and it puts the ball at its muzzle,
  half a length along the barrel;
- the fan pushes along its own angle in world coordinates (one copy of the original applied the
  force in the ball's frame, so the push turned as the ball rolled);
- a ball the funnel swallows comes out just below the nozzle (the original put its centre on
  the nozzle vertex, inside the funnel, and let the solver push it out);
- a see-saw's weight is a point mass fixed to the plank (the original tied a separate shapeless
  body to it with a pivot and a gear joint, the same rigid attachment through two joints), and
  the hinge limits are a rotary limit joint (the original's slide joint on a 1 px lever arm
  limits the same angle).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import pymunk

from actgen.envs.create import objects
from actgen.envs.create.catalog import POLYGON_SIDES, ToolSpec
from actgen.envs.create.world import Behaviour, Collision, Drawable, Layer, Point, Thing

HINGE_MASS = 10.0
HINGE_MOMENT = 10_000.0
"""The plank's moment of inertia: large, so a plank turns slowly (as in the original)."""
HINGE_DRAWN_WIDTH = 2.0
PIVOT_MARK = ((0.0, 0.0), (-1.5, -2.5), (1.5, -2.5))
"""The small triangle drawn under a hinge's pivot, px."""
SEE_SAW_WEIGHT_DISTANCE = 3.0 / 8.0
"""Where a see-saw's weight sits, as a fraction of the plank length from the pivot."""
SEE_SAW_WEIGHT_RADIUS = 1.5
"""Drawn radius of the weight (it has no shape)."""
CANNON_SIZE = (10.0, 7.3)
"""Along and across the barrel, px."""
FAN_SIZE = (6.7, 10.0)
"""Along and across the blowing direction, px."""
FUNNEL_TURN = math.pi / 6
"""At angle 0 the funnel's vertices are at 150°, 270° (the nozzle, pointing down) and 30°."""
FUNNEL_NOZZLE = 1
BUCKET_TURN = math.pi / 4
"""At angle 0 the bucket is an axis-aligned square; its vertices are at 135°, 225°, 315° and 45°."""
BUCKET_TOP = (0, 3)
BUCKET_BOTTOM = (1, 2)
SHAPE_FRICTION = 1.0
"""Friction of fixed boxes, polygons, funnels and buckets."""
MECHANISM_ELASTICITY = 0.5
"""Funnels and buckets: the default elasticity of the original's static polygon class (`FixedPoly`)."""
STATIC_BALL_FRICTION = 0.0
"""Fixed and bouncy balls keep pymunk's default friction."""
SEGMENT_FRICTION = 1.0
"""Ramps and trampolines."""
MUZZLE_MARK_WIDTH = 2.0
FAN_MARK_WIDTH = 1.0
BELT_THICKNESS = 2.0


def _stop(body: pymunk.Body) -> None:
    body.velocity = (0.0, 0.0)
    body.angular_velocity = 0.0
    body.force = (0.0, 0.0)
    body.torque = 0.0


def _move_to(space: pymunk.Space, body: pymunk.Body, point: Point) -> None:
    """Put a body at `point`, at rest (a post-step callback)."""
    body.position = point
    _stop(body)


def _distance(a: Point, b: Point) -> float:
    return math.hypot(a[0] - b[0], a[1] - b[1])


class Cannon(Behaviour):
    """On first touch: the ball moves to the muzzle, stops, and is shot along the barrel."""

    collision_type = Collision.CANNON
    phases = ("begin",)

    def __init__(self, position: Point, angle: float, force: float):
        self.direction = (math.cos(angle), math.sin(angle))
        self.muzzle = (position[0] + CANNON_SIZE[0] / 2 * self.direction[0], position[1] + CANNON_SIZE[0] / 2 * self.direction[1])
        self.impulse = (force * self.direction[0], force * self.direction[1])

    def begin(self, mover: pymunk.Shape, arbiter: pymunk.Arbiter, space: pymunk.Space) -> None:
        space.add_post_step_callback(self._launch, mover.body)
        arbiter.process_collision = False

    def _launch(self, space: pymunk.Space, body: pymunk.Body) -> None:
        body.position = self.muzzle
        body.angle = 0.0
        _stop(body)
        body.apply_impulse_at_world_point(self.impulse, self.muzzle)


class Fan(Behaviour):
    """While a ball overlaps the fan, a constant force pushes it along the fan's angle."""

    collision_type = Collision.FAN
    phases = ("pre_solve",)

    def __init__(self, angle: float, force: float):
        self.force = (force * math.cos(angle), force * math.sin(angle))

    def pre_solve(self, mover: pymunk.Shape, arbiter: pymunk.Arbiter, space: pymunk.Space) -> None:
        mover.body.apply_force_at_world_point(self.force, mover.body.position)
        arbiter.process_collision = False


class Belt(Behaviour):
    """While a ball overlaps the belt, its velocity is set to the belt's: it rides along."""

    collision_type = Collision.BELT
    phases = ("pre_solve",)

    def __init__(self, velocity: float):
        self.velocity = (velocity, 0.0)

    def pre_solve(self, mover: pymunk.Shape, arbiter: pymunk.Arbiter, space: pymunk.Space) -> None:
        mover.body.velocity = self.velocity
        arbiter.process_collision = False


class Funnel(Behaviour):
    """A solid triangle, except that a ball entering through the mouth drops out of the nozzle."""

    collision_type = Collision.FUNNEL
    phases = ("pre_solve",)

    def __init__(self, position: Point, vertices: list[Point]):
        self.corners = [(position[0] + x, position[1] + y) for x, y in vertices]
        self.nozzle = self.corners[FUNNEL_NOZZLE]
        self.mouth = [corner for index, corner in enumerate(self.corners) if index != FUNNEL_NOZZLE]
        outward = (self.nozzle[0] - position[0], self.nozzle[1] - position[1])
        norm = math.hypot(*outward)
        self.outward = (outward[0] / norm, outward[1] / norm)

    def pre_solve(self, mover: pymunk.Shape, arbiter: pymunk.Arbiter, space: pymunk.Space) -> None:
        here = mover.body.position
        to_nozzle = _distance(here, self.nozzle)
        if all(to_nozzle > _distance(here, corner) for corner in self.mouth):
            clearance = mover.radius if isinstance(mover, pymunk.Circle) else 0.0
            exit_point = (self.nozzle[0] + clearance * self.outward[0], self.nozzle[1] + clearance * self.outward[1])
            space.add_post_step_callback(_move_to, mover.body, exit_point)
            arbiter.process_collision = False


class Bucket(Behaviour):
    """A solid square that holds, at its centre, any ball that comes in from the top."""

    collision_type = Collision.BUCKET
    phases = ("pre_solve",)

    def __init__(self, position: Point, vertices: list[Point]):
        self.centre = position
        corners = [(position[0] + x, position[1] + y) for x, y in vertices]
        self.top = [corners[i] for i in BUCKET_TOP]
        self.bottom = [corners[i] for i in BUCKET_BOTTOM]
        self.held: set[pymunk.Body] = set()

    def pre_solve(self, mover: pymunk.Shape, arbiter: pymunk.Arbiter, space: pymunk.Space) -> None:
        body = mover.body
        if body not in self.held:
            here = body.position
            if max(_distance(here, c) for c in self.top) >= min(_distance(here, c) for c in self.bottom):
                return
            self.held.add(body)
        space.add_post_step_callback(_move_to, body, self.centre)
        arbiter.process_collision = False


class RollingFriction(Behaviour):
    """The original's extra friction for values above 1: each step of contact scales a ball's
    spin (and, on hinge planks, its velocity) by 2 - friction."""

    collision_type = Collision.ROLLING_FRICTION
    phases = ("post_solve",)

    def __init__(self, friction: float, damp_velocity: bool):
        self.factor = 2.0 - friction
        self.damp_velocity = damp_velocity

    def post_solve(self, mover: pymunk.Shape, arbiter: pymunk.Arbiter, space: pymunk.Space) -> None:
        if isinstance(mover, pymunk.Circle):
            body = mover.body
            body.angular_velocity *= self.factor
            if self.damp_velocity:
                body.velocity = body.velocity * self.factor


def hinge(
    position: Point,
    length: float,
    friction: float,
    *,
    max_angle: float | None = None,
    weight: tuple[float, bool] | None = None,
    name: str = "Hinge",
    layer: Layer = Layer.TOOL,
) -> Thing:
    """A plank pinned at its centre: free, limited to ±max_angle, or a see-saw.

    `weight` = (mass, on_left) makes a see-saw: it starts tilted to its limit with a point mass
    3/8 of a length from the pivot on the lower end (+x if on_left; the original's screen was
    mirrored, where that end is on the left).
    """
    pivot = objects.static_body(position)
    plank = pymunk.Body(HINGE_MASS, HINGE_MOMENT)
    plank.position = position
    drawables = [Drawable("polygon", pivot, PIVOT_MARK, "mark")]
    if weight is not None:
        mass, on_left = weight
        plank.angle = -max_angle if on_left else max_angle
        offset = SEE_SAW_WEIGHT_DISTANCE * length * (1.0 if on_left else -1.0)
        _attach_point_mass(plank, mass, offset)
        drawables.append(Drawable("disc", plank, ((offset, 0.0),), "mark", SEE_SAW_WEIGHT_RADIUS))
    shape = pymunk.Segment(plank, (-length / 2, 0.0), (length / 2, 0.0), 0.0)
    shape.friction = 0.0
    drawables.insert(0, Drawable("line", plank, ((-length / 2, 0.0), (length / 2, 0.0)), "hinge", HINGE_DRAWN_WIDTH))
    behaviours = {}
    if friction > 1.0:
        shape.collision_type = Collision.ROLLING_FRICTION
        behaviours[shape] = RollingFriction(friction, damp_velocity=True)
    constraints = [pymunk.PivotJoint(pivot, plank, position)]
    if max_angle is not None:
        constraints.append(pymunk.RotaryLimitJoint(pivot, plank, -max_angle, max_angle))
    return Thing(name, position, layer, [pivot, plank], [shape], constraints, drawables, behaviours)


def _attach_point_mass(plank: pymunk.Body, mass: float, offset: float) -> None:
    """Add a point mass at local (offset, 0) to the plank (mass and moment `mass`, as the original's weight body)."""
    total = plank.mass + mass
    centre = mass * offset / total
    plank.moment = plank.moment + plank.mass * centre**2 + mass + mass * (offset - centre) ** 2
    plank.mass = total
    plank.center_of_gravity = (centre, 0.0)


def _segment_tool(spec: ToolSpec, position: Point, color: str) -> Thing:
    return objects.static_segment(
        spec.type, position, spec.length, spec.angle, elasticity=spec.elasticity, friction=SEGMENT_FRICTION, color=color, layer=Layer.TOOL
    )


def _ramp(spec: ToolSpec, position: Point) -> Thing:
    return _segment_tool(spec, position, "fixed")


def _trampoline(spec: ToolSpec, position: Point) -> Thing:
    return _segment_tool(spec, position, "trampoline")


def _material_color(spec: ToolSpec) -> str:
    return "bouncy" if spec.type.startswith("Bouncy") else "fixed"


def _static_ball(spec: ToolSpec, position: Point) -> Thing:
    color = _material_color(spec)
    return objects.static_circle(spec.type, position, spec.length, elasticity=spec.elasticity, friction=STATIC_BALL_FRICTION, color=color)


def _static_box(spec: ToolSpec, position: Point) -> Thing:
    vertices = objects.box_vertices(spec.length, spec.length)
    return objects.static_polygon(spec.type, position, vertices, elasticity=spec.elasticity, friction=SHAPE_FRICTION, color=_material_color(spec))


def _static_polygon(spec: ToolSpec, position: Point) -> Thing:
    sides = POLYGON_SIDES[spec.type.split("_")[1]]
    vertices = objects.regular_polygon(sides, spec.length, spec.angle)
    return objects.static_polygon(spec.type, position, vertices, elasticity=spec.elasticity, friction=SHAPE_FRICTION, color=_material_color(spec))


def _hinge(spec: ToolSpec, position: Point) -> Thing:
    return hinge(position, spec.length, spec.friction, max_angle=spec.max_angle, name=spec.type)


def _see_saw(spec: ToolSpec, position: Point) -> Thing:
    return hinge(position, spec.length, spec.friction, max_angle=spec.max_angle, weight=(spec.ball_mass, spec.on_left), name=spec.type)


def _direction_mark(thing: Thing, angle: float, length: float, width: float) -> None:
    tip = objects.rotated((length, 0.0), angle)
    thing.drawables.append(Drawable("line", thing.bodies[0], ((0.0, 0.0), tip), "mark", width))


def _cannon(spec: ToolSpec, position: Point) -> Thing:
    vertices = objects.box_vertices(*CANNON_SIZE, spec.angle)
    thing = objects.static_polygon(spec.type, position, vertices, color="cannon", sensor=True, collision=Collision.CANNON)
    thing.behaviours[thing.shapes[0]] = Cannon(position, spec.angle, spec.force)
    _direction_mark(thing, spec.angle, CANNON_SIZE[0] / 2, MUZZLE_MARK_WIDTH)
    return thing


def _fan(spec: ToolSpec, position: Point) -> Thing:
    vertices = objects.box_vertices(*FAN_SIZE, spec.angle)
    thing = objects.static_polygon(spec.type, position, vertices, color="fan", sensor=True, collision=Collision.FAN)
    thing.behaviours[thing.shapes[0]] = Fan(spec.angle, spec.force)
    _direction_mark(thing, spec.angle, FAN_SIZE[0] / 2, FAN_MARK_WIDTH)
    return thing


def _belt(spec: ToolSpec, position: Point) -> Thing:
    color = "belt_right" if spec.velocity > 0 else "belt_left"
    thing = objects.static_segment(
        spec.type, position, spec.length, 0.0,
        elasticity=0.0, thickness=BELT_THICKNESS, color=color, layer=Layer.TOOL, sensor=True, collision=Collision.BELT,
    )
    thing.behaviours[thing.shapes[0]] = Belt(spec.velocity)
    return thing


def _funnel(spec: ToolSpec, position: Point) -> Thing:
    vertices = objects.regular_polygon(3, spec.length, FUNNEL_TURN + spec.angle)
    thing = objects.static_polygon(spec.type, position, vertices, elasticity=MECHANISM_ELASTICITY, friction=SHAPE_FRICTION, color="funnel", collision=Collision.FUNNEL)
    thing.behaviours[thing.shapes[0]] = Funnel(position, vertices)
    return thing


def _bucket(spec: ToolSpec, position: Point) -> Thing:
    vertices = objects.regular_polygon(4, spec.length, BUCKET_TURN + spec.angle)
    thing = objects.static_polygon(spec.type, position, vertices, elasticity=MECHANISM_ELASTICITY, friction=SHAPE_FRICTION, color="bucket", collision=Collision.BUCKET)
    thing.behaviours[thing.shapes[0]] = Bucket(position, vertices)
    return thing


BUILDERS: dict[str, Callable[[ToolSpec, Point], Thing]] = {
    "Ramp": _ramp,
    "Trampoline": _trampoline,
    "Fixed_Ball": _static_ball,
    "Bouncy_Ball": _static_ball,
    "Fixed_Box": _static_box,
    "Bouncy_Box": _static_box,
    **{f"{material}_{shape}": _static_polygon for material in ("Fixed", "Bouncy") for shape in POLYGON_SIDES},
    "Hinge": _hinge,
    "Hinge_Constrained": _hinge,
    "See_Saw": _see_saw,
    "Cannon": _cannon,
    "Fan": _fan,
    "Belt": _belt,
    "Funnel": _funnel,
    "Bucket": _bucket,
}


def build_tool(spec: ToolSpec, position: Point) -> Thing | None:
    """The tool centred at `position` (world px; a hinge's pivot), or None for the no-op."""
    if spec.is_no_op:
        return None
    return BUILDERS[spec.type](spec, position)
