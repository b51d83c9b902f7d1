"""The physics of dropping shapes: resting heights, towers, rolling friction, floor and walls, the settle rule."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from actgen.envs.stacking.config import PhysicsConfig, SettleConfig
from actgen.envs.stacking.env import final_reward, tower_height
from actgen.envs.stacking.mjcf import FLOOR_Z, PARK_SPACING, TABLE_HALF_SIZE, TABLE_TOP_Z, WALL_HALF_SIZES, WALL_POSITIONS
from actgen.envs.stacking.shapes import shape
from actgen.envs.stacking.tower import EMPTY_TOP_Z, Tower

from stacking_helpers import identity_distance, shape_at

SETTLE = SettleConfig()
BUFFER = 16
SINK_TOLERANCE = 0.01
"""MuJoCo's contacts are soft: a resting shape sinks into its support by a small fraction of its size."""
IMPACT_TOLERANCE = 0.1
"""Metres a ball thrown at 15 m/s sinks into a (soft) wall at impact."""
TABLE = PhysicsConfig(scene="table")
LOW_ROLLING = PhysicsConfig(rolling_friction=0.005)


@pytest.mark.parametrize("scale_index", [0, 4, -1])
def test_a_cube_dropped_on_the_floor_rests_on_a_face_at_half_its_height(scale_index):
    cube = shape_at("cube", scale_index)
    side = 2 * shape(cube).scale
    tower = Tower([cube], SETTLE, BUFFER)
    tower.drop(0, 0.3)
    assert tower.heights() == pytest.approx([side / 2], abs=SINK_TOLERANCE * side)
    assert tower.origins()[0, 0] == pytest.approx(0.3, abs=1e-3)
    assert identity_distance(tower.orientations()[0]) < 1e-4


@pytest.mark.parametrize("scale_index", [2, -1])
def test_a_cube_dropped_on_a_cube_makes_a_tower_twice_as_tall(scale_index):
    cube = shape_at("cube", scale_index)
    side = 2 * shape(cube).scale
    tower = Tower([cube, cube], SETTLE, BUFFER)
    tower.drop(0, 0.0)
    tower.drop(1, 0.0)
    lower, upper = tower.heights()
    assert lower == pytest.approx(side / 2, abs=SINK_TOLERANCE * side)
    assert upper + side / 2 == pytest.approx(2 * side, abs=2 * SINK_TOLERANCE * side)


def test_heights_are_measured_from_the_body_origin_as_the_original_did():
    """The dome's origin is the middle of its 1-unit-tall mesh and the hat's is at its base, not their centres of mass."""
    dome, hat = shape_at("dome", -1), shape_at("hat", -1)
    tower = Tower([dome, hat], SETTLE, BUFFER)
    tower.drop(0, -0.6)
    tower.drop(1, 0.6)
    dome_height, hat_height = tower.heights()
    assert dome_height == pytest.approx(0.5 * shape(dome).scale, abs=SINK_TOLERANCE)
    assert abs(hat_height) < SINK_TOLERANCE
    assert tower.centres()[1, 2] - TABLE_TOP_Z > 0.3 * shape(hat).scale


def test_the_next_shape_is_dropped_with_its_origin_above_the_bounding_sphere_of_the_tower():
    cube = shape_at("cube", -1)
    half = shape(cube).scale
    tower = Tower([cube, cube], SETTLE, BUFFER)
    assert tower.top() == EMPTY_TOP_Z
    tower.drop(0, 0.0)
    # A cube's bounding sphere reaches sqrt(3) half-sides above its centre.
    top = tower.top()
    assert top - TABLE_TOP_Z == pytest.approx(half + np.sqrt(3) * half, abs=SINK_TOLERANCE * half)
    tower.place(1, 0.0)
    assert tower.origins()[1, 2] == pytest.approx(top + np.sqrt(3) * half - 0.1 * half)


def test_rolling_friction_is_the_originals_025_m_so_a_ball_rests_on_a_ball_unless_lowered():
    """A ball of radius 0.37 m set on an equal ball with the contact 0.5 degrees off vertical stays
    there at the original's rolling friction (0.25 m) and rolls off at 0.005 m. (At 2 degrees it rolls
    off at 0.25 too: the lower ball rolls as well.)"""
    ball = shape_at("sphere", 15)
    radius = shape(ball).scale
    tilt = np.radians(0.5)
    heights = {}
    for physics in (PhysicsConfig(), LOW_ROLLING):
        tower = Tower([ball, ball], SETTLE, BUFFER, physics)
        assert tower.model.geom_friction[tower.geoms[0]] == pytest.approx([2.0, 2.0, physics.rolling_friction])
        tower.drop(0, 0.0)
        lower = tower.origins()[0].copy()
        tower.place(1, 0.0)
        address = tower.qpos_address[1]
        tower.data.qpos[address : address + 3] = lower + 2 * radius * np.array([np.sin(tilt), 0.0, np.cos(tilt)])
        tower.settle()
        heights[physics.rolling_friction] = tower.heights()[1]
    assert heights[0.25] > 2.5 * radius, "still on top (its centre 3 radii up, less a small slide)"
    assert heights[0.005] < 1.5 * radius


def test_a_box_dropped_centred_on_a_box_stays_on_top_even_at_low_rolling_friction():
    """The control for the rolling ball: a flat top holds what is dropped on it."""
    box = shape_at("half_rectangle", -1)
    tower = Tower([box, box], SETTLE, BUFFER, LOW_ROLLING)
    tower.drop(0, 0.0)
    tower.drop(1, 0.05 * shape(box).scale)
    assert tower.heights()[1] > tower.heights()[0]


def test_on_the_original_floor_nothing_falls_off():
    cube = shape_at("cube", -1)
    tower = Tower([cube], SETTLE, BUFFER)
    tower.drop(0, TABLE_HALF_SIZE[0] + 1.0)
    assert tower.heights() == pytest.approx([shape(cube).scale], abs=SINK_TOLERANCE)


@pytest.mark.parametrize(("wall", "axis"), [(0, 0), (2, 1)])
def test_the_invisible_walls_stop_a_ball_thrown_at_them(wall, axis):
    """The left wall (x = -2.9) and the back wall (y = -3.9) turn back a ball thrown at 15 m/s."""
    ball = shape_at("sphere", 15)
    radius = shape(ball).scale
    tower = Tower([ball], SETTLE, BUFFER)
    tower.place(0, 0.0)
    tower.data.qvel[axis] = -15.0
    closest = np.inf
    for _ in range(SETTLE.max_steps):
        mujoco.mj_step(tower.model, tower.data)
        closest = min(closest, tower.origins()[0, axis])
    surface = WALL_POSITIONS[wall][axis] + WALL_HALF_SIZES[wall][axis]
    assert closest == pytest.approx(surface + radius, abs=IMPACT_TOLERANCE)
    assert tower.origins()[0, axis] > surface + radius - SINK_TOLERANCE


def test_on_the_table_a_shape_dropped_beyond_its_edge_falls_to_the_floor_and_does_not_count():
    cube = shape_at("cube", -1)
    half = shape(cube).scale
    tower = Tower([cube], SETTLE, BUFFER, TABLE)
    tower.drop(0, TABLE_HALF_SIZE[0] + 2 * half)
    assert tower.centres()[0, 2] == pytest.approx(FLOOR_Z + half, abs=SINK_TOLERANCE * half)
    assert not tower.on_table()[0]
    assert len(tower.heights()) == 0
    assert tower_height(tower.heights()) == 0.0
    assert final_reward(tower.heights()) == 0.0
    assert tower.top() == EMPTY_TOP_Z


@pytest.mark.parametrize("engine", ["fast", "plain"])
def test_shapes_not_dropped_stay_parked_and_still(engine):
    shapes = [shape_at("cube", -1), shape_at("sphere", 10), shape_at("arch", 3)]
    tower = Tower(shapes, SettleConfig(engine=engine), BUFFER)
    parked_before = tower.centres()[1:].copy()
    tower.drop(0, 0.0)
    mujoco.mj_kinematics(tower.model, tower.data)
    # The plain engine lets them fall for one step after each pinning, as the original did.
    np.testing.assert_allclose(tower.centres()[1:], parked_before, atol=1e-3)
    assert tower.centres()[1:, 2].max() < TABLE_TOP_Z - PARK_SPACING / 2


def test_a_fixed_settle_runs_the_originals_300_steps_every_drop():
    tower = Tower([shape_at("cube", 0), shape_at("sphere", 3)], SETTLE, BUFFER)
    assert [tower.drop(0, 0.0), tower.drop(1, 0.5)] == [300, 300]
    assert tower.physics_steps == 600


def test_an_adaptive_settle_stops_once_the_dropped_shapes_are_still_for_3_steps():
    rule = SettleConfig(mode="adaptive")
    tower = Tower([shape_at("cube", 0)], rule, BUFFER)
    steps = tower.drop(0, 0.0)
    assert rule.min_steps + rule.still_steps <= steps < rule.max_steps
    assert np.abs(tower.data.qvel[tower.dof_address[0] : tower.dof_address[0] + 6]).max() < rule.speed_threshold


@pytest.mark.parametrize("type_name", ["arch", "hat", "dome", "half_rectangle", "cylinder", "tetrahedron"])
def test_flat_bottomed_shapes_come_to_rest_upright(type_name):
    """Meshes collide as their hulls and still settle (not rock on a single contact)."""
    tower = Tower([shape_at(type_name, -1)], SETTLE, BUFFER)
    tower.drop(0, 0.0)
    assert identity_distance(tower.orientations()[0]) < 1e-3
    assert np.abs(tower.data.qvel[:6]).max() < 1e-3


def test_dropping_a_shape_twice_is_refused():
    tower = Tower([shape_at("cube", 0)], SETTLE, BUFFER)
    tower.drop(0, 0.0)
    with pytest.raises(ValueError):
        tower.drop(0, 0.0)
