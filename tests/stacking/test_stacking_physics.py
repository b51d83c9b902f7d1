"""The physics of dropping shapes: resting heights, towers, rolling balls, the table's edge."""

from __future__ import annotations

import numpy as np
import pytest

from actgen.envs.stacking.config import SettleConfig
from actgen.envs.stacking.env import final_reward, tower_height
from actgen.envs.stacking.mjcf import FLOOR_Z, PARK_SPACING, TABLE_HALF_SIZE, TABLE_TOP_Z
from actgen.envs.stacking.shapes import shape
from actgen.envs.stacking.tower import Tower

from stacking_helpers import identity_distance, shape_at

SETTLE = SettleConfig()
BUFFER = 16
SINK_TOLERANCE = 0.01
"""MuJoCo's contacts are soft: a resting shape sinks into its support by a small fraction of its size."""


def settled_drop(tower: Tower, slot: int, x: float) -> None:
    steps = tower.drop(slot, x)
    assert steps < SETTLE.max_steps, "the shape should come to rest before the step cap"


@pytest.mark.parametrize("scale_index", [0, 4, -1])
def test_a_cube_dropped_on_the_table_rests_on_a_face_at_half_its_height(scale_index):
    cube = shape_at("cube", scale_index)
    side = 2 * shape(cube).scale
    tower = Tower([cube], SETTLE, BUFFER)
    settled_drop(tower, 0, 0.3)
    assert tower.heights() == pytest.approx([side / 2], abs=SINK_TOLERANCE * side)
    assert tower.centres()[0, 0] == pytest.approx(0.3, abs=1e-3)
    assert identity_distance(tower.orientations()[0]) < 1e-4


@pytest.mark.parametrize("scale_index", [2, -1])
def test_a_cube_dropped_on_a_cube_makes_a_tower_twice_as_tall(scale_index):
    cube = shape_at("cube", scale_index)
    side = 2 * shape(cube).scale
    tower = Tower([cube, cube], SETTLE, BUFFER)
    settled_drop(tower, 0, 0.0)
    settled_drop(tower, 1, 0.0)
    lower, upper = tower.heights()
    assert lower == pytest.approx(side / 2, abs=SINK_TOLERANCE * side)
    assert upper + side / 2 == pytest.approx(2 * side, abs=2 * SINK_TOLERANCE * side)


def test_the_next_shape_is_dropped_from_above_the_bounding_sphere_of_the_tower():
    cube = shape_at("cube", -1)
    half = shape(cube).scale
    tower = Tower([cube], SETTLE, BUFFER)
    assert tower.top() == TABLE_TOP_Z
    settled_drop(tower, 0, 0.0)
    # A cube's bounding sphere reaches sqrt(3) half-sides above its centre.
    assert tower.top() - TABLE_TOP_Z == pytest.approx(half + np.sqrt(3) * half, abs=SINK_TOLERANCE * half)


@pytest.mark.parametrize("scale_index", [5, 15, 29])
def test_a_ball_dropped_slightly_off_centre_on_a_ball_does_not_stay_on_top(scale_index):
    ball = shape_at("sphere", scale_index)
    radius = shape(ball).scale
    tower = Tower([ball, ball], SETTLE, BUFFER)
    settled_drop(tower, 0, 0.0)
    tower.drop(1, 0.05 * radius)
    tower.settle()
    on_top_height = 3 * radius
    upper_height = tower.centres()[1, 2] - TABLE_TOP_Z
    assert upper_height < 1.5 * radius < on_top_height


def test_a_box_dropped_centred_on_a_box_stays_on_top():
    """The control for the rolling ball: a flat top holds what is dropped on it."""
    box = shape_at("half_rectangle", -1)
    tower = Tower([box, box], SETTLE, BUFFER)
    settled_drop(tower, 0, 0.0)
    settled_drop(tower, 1, 0.05 * shape(box).scale)
    assert tower.heights()[1] > tower.heights()[0]


def test_a_shape_dropped_beyond_the_table_falls_to_the_floor_and_does_not_count():
    cube = shape_at("cube", -1)
    half = shape(cube).scale
    tower = Tower([cube], SETTLE, BUFFER)
    settled_drop(tower, 0, TABLE_HALF_SIZE[0] + 2 * half)
    assert tower.centres()[0, 2] == pytest.approx(FLOOR_Z + half, abs=SINK_TOLERANCE * half)
    assert not tower.on_table()[0]
    assert len(tower.heights()) == 0
    assert tower_height(tower.heights()) == 0.0
    assert final_reward(tower.heights()) == 0.0
    assert tower.top() == TABLE_TOP_Z


def test_shapes_not_dropped_stay_parked_and_still():
    shapes = [shape_at("cube", -1), shape_at("sphere", 10), shape_at("arch", 3)]
    tower = Tower(shapes, SETTLE, BUFFER)
    parked_before = tower.centres()[1:].copy()
    settled_drop(tower, 0, 0.0)
    np.testing.assert_allclose(tower.centres()[1:], parked_before, atol=1e-9)
    assert tower.centres()[1:, 2].max() < FLOOR_Z - PARK_SPACING / 2
    assert np.abs(tower.data.qvel[tower.dof_address[1]:]).max() < 1e-9


@pytest.mark.parametrize("type_name", ["arch", "hat", "dome", "half_rectangle", "cylinder"])
def test_flat_bottomed_shapes_come_to_rest_on_the_table(type_name):
    """Non-convex meshes collide as their hulls and still settle (not rock on a single contact)."""
    tower = Tower([shape_at(type_name, -1)], SETTLE, BUFFER)
    settled_drop(tower, 0, 0.0)
    assert identity_distance(tower.orientations()[0]) < 1e-3


def test_dropping_a_shape_twice_is_refused():
    tower = Tower([shape_at("cube", 0)], SETTLE, BUFFER)
    tower.drop(0, 0.0)
    with pytest.raises(ValueError):
        tower.drop(0, 0.0)
