"""Each tool type does what it should, measured on a ball in an otherwise empty world."""

import math

import numpy as np
import pytest

from actgen.envs.create import objects
from actgen.envs.create.catalog import tool_catalog
from actgen.envs.create.tools import build_tool
from actgen.envs.create.world import GRAVITY, TIME_STEP, World

G = -GRAVITY[1]
CENTRE = (42.0, 30.0)


def find(tool_type, **params):
    """The first tool of a type whose parameters match (angles in degrees)."""
    for spec in tool_catalog():
        if spec.type != tool_type:
            continue
        values = {name: math.degrees(getattr(spec, name)) if name in ("angle", "max_angle") else getattr(spec, name) for name in params}
        if all(value == pytest.approx(params[name]) for name, value in values.items()):
            return spec
    raise LookupError((tool_type, params))


def scene(spec=None, ball_at=(42.0, 50.0), velocity=(0.0, 0.0), at=CENTRE):
    world = World()
    thing = build_tool(spec, at) if spec is not None else None
    if thing is not None:
        world.add(thing)
    ball = objects.ball("probe", ball_at, color="marker")
    ball.body.velocity = velocity
    world.add(ball)
    return world, thing, ball.body


def run(world, body, steps):
    """The ball's positions and velocities over `steps` physics steps: two [steps, 2] arrays."""
    positions, velocities = [], []
    for _ in range(steps):
        world.space.step(TIME_STEP)
        positions.append(tuple(body.position))
        velocities.append(tuple(body.velocity))
    return np.array(positions), np.array(velocities)


def rebound_height(spec, drop=30.0, steps=900):
    """How high a ball dropped from `drop` px above the flat surface of `spec` comes back up after its first bounce, px."""
    world, _, body = scene(spec, ball_at=(CENTRE[0], CENTRE[1] + drop))
    positions, velocities = run(world, body, steps)
    bounce = int(np.argmax(velocities[:, 1] > 0))
    apex = bounce + int(np.argmax(velocities[bounce:, 1] <= 0))
    return positions[apex, 1] - positions[bounce, 1]


def test_a_ball_bounces_higher_off_a_trampoline_than_off_a_ramp():
    ramp = rebound_height(find("Ramp", elasticity=0.5, angle=0, length=22))
    soft_trampoline = rebound_height(find("Trampoline", elasticity=0.8, angle=0, length=22))
    trampoline = rebound_height(find("Trampoline", elasticity=1.2, angle=0, length=22))
    fall = 30.0 - (1.0 + 4.0)  # to where the ball (radius 4) meets the segment (radius 1)
    # the rebound height is e² times the fall (the ball's own elasticity is 1)
    assert ramp == pytest.approx(0.5**2 * fall, rel=0.1)
    assert soft_trampoline == pytest.approx(0.8**2 * fall, rel=0.1)
    assert trampoline == pytest.approx(1.2**2 * fall, rel=0.1)
    assert trampoline > fall > soft_trampoline > ramp


@pytest.mark.parametrize("angle, force", [(45, 100), (150, 60), (270, 120)])
def test_a_cannon_launches_along_its_angle(angle, force):
    world, _, body = scene(find("Cannon", angle=angle, force=force), ball_at=(42.0, 40.0))
    _, velocities = run(world, body, 90)
    launched = np.flatnonzero(np.hypot(*velocities.T) > 4.0)[0]
    velocity = velocities[launched]
    assert math.degrees(math.atan2(velocity[1], velocity[0])) % 360 == pytest.approx(angle, abs=1.0)
    assert np.hypot(*velocity) == pytest.approx(force / objects.BALL_MASS, rel=0.02)  # an impulse of `force` on mass 10


def test_a_fan_pushes_along_its_angle_while_the_ball_is_in_it():
    fan = find("Fan", angle=0, force=120)
    still, _, still_body = scene(None, ball_at=(42.0, 36.0))
    pushed, _, pushed_body = scene(fan, ball_at=(42.0, 36.0))
    free, _ = run(still, still_body, 120)
    blown, velocities = run(pushed, pushed_body, 120)
    assert free[-1, 0] == pytest.approx(42.0)
    # 120 / 10 = 12 px/s² along +x while the ball overlaps the 6.7 px deep fan
    assert blown[-1, 0] > 42.0 + 10.0
    assert np.all(np.diff(velocities[:, 0]) >= -1e-9)
    assert blown[-1, 1] == pytest.approx(free[-1, 1], abs=1e-6)  # sideways only: the fall is untouched


def test_a_fan_pointing_up_holds_a_ball_against_gravity():
    world, _, body = scene(find("Fan", angle=90, force=120), ball_at=(42.0, 32.0))
    positions, _ = run(world, body, 150)
    assert positions[:, 1].max() > 32.0  # 12 px/s² up beats 2 px/s² down


@pytest.mark.parametrize("velocity", [6.0, -3.0])
def test_a_belt_carries_a_ball_at_its_speed(velocity):
    world, _, body = scene(find("Belt", length=24, velocity=velocity), ball_at=(42.0, 36.0))
    positions, velocities = run(world, body, 60)
    on_belt = positions[:, 1] <= CENTRE[1] + objects.BALL_RADIUS + 1.0  # the belt's radius is 1
    assert on_belt.sum() > 20
    np.testing.assert_allclose(velocities[on_belt, 0], velocity, atol=1e-9)
    travelled = positions[-1, 0] - positions[np.argmax(on_belt), 0]
    assert travelled == pytest.approx(velocity * (on_belt.sum() - 1) * TIME_STEP, rel=0.05)


def test_a_funnel_lets_a_ball_in_at_the_mouth_and_out_of_the_nozzle():
    funnel = find("Funnel", angle=0, length=11)
    world, _, body = scene(funnel, ball_at=(43.0, 48.0))
    positions, _ = run(world, body, 600)
    nozzle_y = CENTRE[1] - 11.0
    assert positions[-1, 1] < nozzle_y - 20.0  # went through
    below = positions[positions[:, 1] < nozzle_y]
    np.testing.assert_allclose(below[:, 0], CENTRE[0], atol=1e-6)  # straight out of the nozzle


def test_a_funnel_is_solid_from_below():
    world, _, body = scene(find("Funnel", angle=0, length=11), ball_at=(42.0, 8.0), velocity=(0.0, 10.0))
    positions, _ = run(world, body, 300)
    assert positions[:, 1].max() < CENTRE[1] - 11.0  # bounced off the nozzle end


@pytest.mark.parametrize("tool_type", ["Funnel", "Bucket"])
def test_funnels_and_buckets_bounce_a_ball_back_at_half_its_speed(tool_type):
    """Their elasticity is the original's 0.5 (the ball's own is 1, and pymunk multiplies them)."""
    spec = find(tool_type, angle=0, length=7)
    world, _, body = scene(spec, ball_at=(CENTRE[0], 10.0), velocity=(0.0, 10.0))
    _, velocities = run(world, body, 300)
    bounce = int(np.argmax(velocities[:, 1] < 0))
    assert -velocities[bounce, 1] == pytest.approx(0.5 * velocities[bounce - 1, 1], rel=0.05)


def test_a_bucket_captures_a_ball_from_above():
    world, _, body = scene(find("Bucket", angle=0, length=7), ball_at=(44.0, 45.0))
    positions, _ = run(world, body, 600)
    caught = np.flatnonzero(np.hypot(*(positions - CENTRE).T) < 0.1)
    assert len(caught) and np.allclose(positions[caught[0] :], CENTRE, atol=0.01)
    assert body.velocity.length == pytest.approx(0.0, abs=0.1)


def test_a_see_saw_tilts_under_load_and_not_without():
    spec = find("See_Saw", length=20, max_angle=35, on_left=True, ball_mass=2)
    empty, plank, _ = scene(spec, ball_at=(80.0, 80.0))
    run(empty, plank.body, 300)
    assert math.degrees(plank.body.angle) == pytest.approx(-35.0, abs=0.5)  # starts at its limit, weight side down
    loaded, plank, _ = scene(spec, ball_at=(CENTRE[0] - 7.0, 45.0))  # dropped on the raised end
    run(loaded, plank.body, 300)
    assert math.degrees(plank.body.angle) > -35.0 + 10.0


@pytest.mark.parametrize("max_angle", [5, 35, 80])
def test_a_constrained_hinge_turns_no_further_than_its_limit(max_angle):
    spec = find("Hinge_Constrained", length=20, max_angle=max_angle, friction=1.0)
    world, plank, _ = scene(spec, ball_at=(CENTRE[0] + 9.0, 60.0))
    tilt = 0.0
    for _ in range(400):
        world.space.step(TIME_STEP)
        tilt = max(tilt, abs(plank.body.angle))
    assert 0.5 * math.radians(max_angle) < tilt <= math.radians(max_angle) + 0.02


def test_a_free_hinge_turns_when_hit_off_centre():
    world, plank, _ = scene(find("Hinge", length=30, friction=1.0), ball_at=(CENTRE[0] + 12.0, 60.0))
    run(world, plank.body, 300)
    assert plank.body.angle < -0.05  # the struck +x end went down
    assert plank.body.position == pytest.approx(CENTRE)  # pinned at its centre


def test_rough_hinges_slow_a_rolling_ball():
    positions = {}
    for friction in (1.0, 1.1):
        world, _, body = scene(find("Hinge_Constrained", length=20, max_angle=5, friction=friction), ball_at=(36.0, 34.2), velocity=(3.0, 0.0))
        positions[friction], _ = run(world, body, 60)
    assert positions[1.1][-1, 0] < positions[1.0][-1, 0] - 1.0


@pytest.mark.parametrize("tool_type", ["Fixed_Ball", "Fixed_Box", "Fixed_Triangle", "Bouncy_Hexagon"])
def test_static_shapes_are_solid(tool_type):
    spec = next(spec for spec in tool_catalog() if spec.type == tool_type and spec.length >= 5)
    world, shape, body = scene(spec, ball_at=(43.0, 50.0))
    positions, _ = run(world, body, 600)
    gaps = [shape.shapes[0].point_query(tuple(point)).distance for point in positions]
    assert min(gaps) > objects.BALL_RADIUS - 0.5  # the ball meets the shape and never sinks into it
    assert min(gaps) < objects.BALL_RADIUS + 0.5


def test_the_no_op_places_nothing():
    assert build_tool(tool_catalog()[-1], CENTRE) is None
