"""The shape set: ids, scales, colours, meshes (checked through MuJoCo's masses), features, splits."""

from __future__ import annotations

import colorsys

import numpy as np
import pytest

from actgen.envs.stacking import shapes
from actgen.envs.stacking.config import SettleConfig
from actgen.envs.stacking.env import CYLINDER_IDS
from actgen.envs.stacking.shapes import (
    CONE_HIRES_SEGMENTS,
    CONE_SEGMENTS,
    NUM_SHAPES,
    ROUND_PROFILE_SEGMENTS,
    SHAPE_TYPES,
    TYPE_NAMES,
    all_shapes,
    ground_truth_features,
    shape,
    type_ids,
)
from actgen.envs.stacking.suite import scale_splits
from actgen.envs.stacking.tower import Tower

from stacking_helpers import shape_at

DENSITY = 1000.0
"""MuJoCo's default density (kg / m^3): a geom's mass is its volume times this."""


def polygon_area(sides: int) -> float:
    """Area of the regular polygon inscribed in the unit circle."""
    return sides / 2 * np.sin(2 * np.pi / sides)


HALF_DISC = ROUND_PROFILE_SEGMENTS / 2 * np.sin(np.pi / ROUND_PROFILE_SEGMENTS)
"""Area of the unit half disc as the meshes approximate it."""
UNIT_VOLUMES = {
    "cube": 2 * 2 * 2,
    "rectangle": 2 * 2 * 4,
    "horizontal_rectangle": 4 * 2 * 2,
    "half_rectangle": 4 * 2 * 1,
    "triangle": (2 * 2 / 2) * 2,
    "middle_triangle": (2 * 2 / 2) * 2,
    "tall_triangle": (2 * 4 / 2) * 2,
    "tetrahedron": (3 * np.sqrt(3) / 4) * 2 / 3,
    "cone": polygon_area(CONE_SEGMENTS) * 2 / 3,
    "cone-hires": polygon_area(CONE_HIRES_SEGMENTS) * 2 / 3,
    "dome": HALF_DISC * 2,
    "arch": 4 * 2 * 2 - HALF_DISC * 2,
    "hat": 2 * 2 * 0.5 + (1.2 + 1.0) / 2 * 1.5 * 2,
    "sphere": 4 / 3 * np.pi,
    "capsule": np.pi * 2 + 4 / 3 * np.pi,
    "cylinder": np.pi * 2,
}
"""Volume of each type at scale 1, from its solid: prisms are profile area x depth 2, cones base x height / 3."""


def test_there_are_810_shapes_in_16_types_with_the_reference_counts():
    assert NUM_SHAPES == len(all_shapes()) == 810
    counts = {shape_type.name: shape_type.count for shape_type in SHAPE_TYPES}
    assert counts == {name: 30 if name in ("cone", "cone-hires", "sphere", "capsule", "cylinder") else 60 for name in TYPE_NAMES}
    assert [s.id for s in all_shapes()] == list(range(NUM_SHAPES))


def test_ids_follow_sorted_mesh_names_then_the_primitives_in_the_original_order():
    meshes = TYPE_NAMES[:13]
    assert meshes == sorted(meshes)
    assert TYPE_NAMES[13:] == ["sphere", "capsule", "cylinder"]
    np.testing.assert_array_equal(type_ids("cylinder"), np.arange(780, 810))
    assert [round(shape(i).scale, 2) for i in CYLINDER_IDS] == [0.33, 0.34, 0.36]


def test_scales_and_rotations_follow_the_reference_grids():
    cubes = [shape(i) for i in type_ids("cube")]
    np.testing.assert_allclose(sorted({s.scale for s in cubes}), np.linspace(0.1, 0.6, 10) * 0.8)
    np.testing.assert_allclose(sorted({s.angle for s in cubes}), np.arange(6) * np.pi / 4 / 6)
    triangles = [shape(i) for i in type_ids("triangle")]
    assert max(s.angle for s in triangles) == pytest.approx(2 * np.pi * 9 / 10)


def test_every_shape_has_a_fixed_colour_in_the_reference_hsv_ranges():
    for s in all_shapes():
        hue, saturation, value = colorsys.rgb_to_hsv(*s.rgba[:3])
        assert 0.5 <= saturation <= 1.0 and 0.5 <= value <= 1.0 and s.rgba[3] == 1.0
    colours = [s.rgba for s in all_shapes()]
    shapes.all_shapes.cache_clear()
    assert [s.rgba for s in all_shapes()] == colours, "colours are seeded, not drawn anew"
    assert len(set(colours)) == NUM_SHAPES


@pytest.mark.parametrize("type_name", TYPE_NAMES)
def test_mujoco_weighs_each_mesh_as_the_solid_it_should_be(type_name):
    """A mass equal to density x volume means the mesh is closed, faces outward and has the intended form."""
    shape_id = shape_at(type_name, -1)
    tower = Tower([shape_id], SettleConfig(), 16)
    mass = tower.model.body_mass[tower.bodies[0]]
    assert mass == pytest.approx(DENSITY * UNIT_VOLUMES[type_name] * shape(shape_id).scale ** 3, rel=1e-6)


def test_ground_truth_features_are_scale_rotation_and_one_hot_type():
    features = ground_truth_features()
    assert features.shape == (NUM_SHAPES, 2 + 16) and features.dtype == np.float32
    np.testing.assert_allclose(features[:, 0], [s.scale for s in all_shapes()], rtol=1e-6)
    np.testing.assert_allclose(features[:, 1], [s.angle for s in all_shapes()], rtol=1e-6)
    np.testing.assert_array_equal(features[:, 2:].argmax(axis=1), [s.type_index for s in all_shapes()])
    np.testing.assert_array_equal(features[:, 2:].sum(axis=1), np.ones(NUM_SHAPES))


def test_the_split_trains_on_half_of_each_types_scales_and_halves_the_rest_into_validation_and_test():
    splits = scale_splits(seed=0)
    assert (len(splits.train), len(splits.val), len(splits.test)) == (405, 200, 205)
    np.testing.assert_array_equal(np.sort(np.concatenate([splits.train, splits.val, splits.test])), np.arange(NUM_SHAPES))
    membership = splits.membership(NUM_SHAPES)
    for type_index, shape_type in enumerate(SHAPE_TYPES):
        of_type = [s for s in all_shapes() if s.type_index == type_index]
        train_scales = {s.scale_index for s in of_type if membership[s.id] == 0}
        held_out_scales = {s.scale_index for s in of_type if membership[s.id] != 0}
        assert len(train_scales) == (shape_type.scales + 1) // 2
        assert not train_scales & held_out_scales
        val = sum(membership[s.id] == 1 for s in of_type)
        test = sum(membership[s.id] == 2 for s in of_type)
        assert test - val in (0, 1)


def test_the_split_is_seeded():
    first, again, other = scale_splits(3), scale_splits(3), scale_splits(4)
    np.testing.assert_array_equal(first.train, again.train)
    np.testing.assert_array_equal(first.val, again.val)
    assert not np.array_equal(first.train, other.train)
