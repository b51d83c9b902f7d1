"""The shape set: ids, scales, colours, meshes (checked through MuJoCo's masses), features, splits."""

from __future__ import annotations

import colorsys
import json
from importlib import resources
from pathlib import Path

import mujoco
import numpy as np
import pytest

from actgen.envs.stacking import shapes
from actgen.envs.stacking.config import SettleConfig
from actgen.envs.stacking.env import CYLINDER_IDS
from actgen.envs.stacking.shapes import (
    NON_CONVEX_TYPES,
    NUM_SHAPES,
    SHAPE_TYPES,
    TYPE_NAMES,
    all_shapes,
    ground_truth_features,
    shape,
    type_ids,
)
from actgen.envs.stacking.suite import original_splits, scale_splits
from actgen.envs.stacking.tower import Tower

from stacking_helpers import shape_at

SHARED_REFERENCE = Path(__file__).resolve().parents[3] / "shared" / "reference"
"""The project's reference material, where this checkout has it (the package carries copies of what it uses)."""
PACKAGE_MESHES = resources.files("actgen.data").joinpath("stacking", "meshes.json")
MESH_TYPES = [name for name in TYPE_NAMES if shape(type_ids(name)[0]).type.primitive is None]

DENSITY = 1000.0
"""MuJoCo's default density (kg / m^3): a geom's mass is its volume times this."""
HULL_VOLUMES = {"arch": 4 * 2 * 2}
"""The hull of a non-convex mesh, by hand: the arch's is the 4 x 2 x 2 block its opening is cut from."""
HULL_SLACK = {"dome": 1e-3, "hat": 1e-4}
"""The dome's and the hat's STL files are slightly dented (by 0.04% and 0.003% of their volume): their
hulls are that much larger than the meshes, and the vertex checks pin the hulls exactly. MuJoCo's
volume of a dented mesh differs from the divergence theorem's by as much."""
FLOAT32_SLACK = 1e-6
"""Metres: MuJoCo keeps mesh vertices in single precision."""


def reference_mesh(type_name: str) -> tuple[np.ndarray, np.ndarray]:
    entry = json.loads(PACKAGE_MESHES.read_text())[type_name]
    return np.array(entry["vertices"]), np.array(entry["faces"])


def closed_mesh_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """The volume of a closed, outward-facing triangle mesh (the divergence theorem, one tetrahedron per face)."""
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6)


def mujoco_hull(tower: Tower, slot: int) -> tuple[np.ndarray, np.ndarray]:
    """World vertices and triangles of the convex hull MuJoCo collides the shape of `slot` as."""
    model, data = tower.model, tower.data
    geom = tower.colliders[slot]
    mesh = model.geom_dataid[geom]
    local = model.mesh_vert[model.mesh_vertadr[mesh] : model.mesh_vertadr[mesh] + model.mesh_vertnum[mesh]]
    world = data.geom_xpos[geom] + local @ data.geom_xmat[geom].reshape(3, 3).T
    graph = model.mesh_graph[model.mesh_graphadr[mesh] :]
    vertex_count, face_count = graph[0], graph[1]
    face_start = 2 + 3 * vertex_count + 3 * face_count
    faces = graph[face_start : face_start + 3 * face_count].reshape(-1, 3)
    return world, faces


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


@pytest.mark.skipif(not SHARED_REFERENCE.exists(), reason="no shared reference material in this checkout")
def test_the_packaged_meshes_are_the_reference_copy():
    assert json.loads(PACKAGE_MESHES.read_text()) == json.loads((SHARED_REFERENCE / "stacking" / "meshes.json").read_text())


@pytest.mark.parametrize("type_name", MESH_TYPES)
def test_each_meshs_collision_hull_is_the_original_meshs_hull_at_the_grids_scale(type_name):
    """MuJoCo's hull is the hull of meshes.json scaled by hand: its corners are mesh vertices, no mesh
    vertex lies outside it, and its volume and bounding box are the mesh's (the arch's: its block's)."""
    shape_id = shape_at(type_name, -1)
    scale = shape(shape_id).scale
    tower = Tower([shape_id], SettleConfig(), 16)
    tower.data.qpos[:3] = 0.0
    mujoco.mj_kinematics(tower.model, tower.data)
    vertices, faces = reference_mesh(type_name)
    scaled = vertices * scale
    hull_vertices, hull_faces = mujoco_hull(tower, 0)
    corners = np.unique(hull_faces)
    distances = np.linalg.norm(hull_vertices[corners, None] - scaled[None], axis=2)
    assert distances.min(axis=1).max() < FLOAT32_SLACK
    a, b, c = (hull_vertices[hull_faces[:, k]] for k in range(3))
    normals = np.cross(b - a, c - a)
    assert (np.einsum("fj,vfj->vf", normals, scaled[:, None] - a[None]) <= FLOAT32_SLACK).all(), "a mesh vertex outside the hull"
    mesh_volume = closed_mesh_volume(vertices, faces)
    hull_volume = closed_mesh_volume(hull_vertices, hull_faces) / scale**3
    assert hull_volume == pytest.approx(HULL_VOLUMES.get(type_name, mesh_volume), rel=HULL_SLACK.get(type_name, 1e-6))
    np.testing.assert_allclose(hull_vertices.min(axis=0), scaled.min(axis=0), atol=FLOAT32_SLACK)
    np.testing.assert_allclose(hull_vertices.max(axis=0), scaled.max(axis=0), atol=FLOAT32_SLACK)


@pytest.mark.parametrize("type_name", sorted(set(MESH_TYPES) - NON_CONVEX_TYPES))
def test_mujoco_weighs_each_convex_mesh_as_the_original_solid(type_name):
    shape_id = shape_at(type_name, 2)
    tower = Tower([shape_id], SettleConfig(), 16)
    volume = closed_mesh_volume(*reference_mesh(type_name)) * shape(shape_id).scale ** 3
    assert tower.model.body_mass[tower.bodies[0]] == pytest.approx(DENSITY * volume, rel=HULL_SLACK.get(type_name, 1e-6))


def test_a_rotated_shape_is_turned_about_the_vertical_by_its_grid_angle():
    shape_id = shape_at("hat", 0) + 3
    angle = shape(shape_id).angle
    tower = Tower([shape_id], SettleConfig(), 16)
    tower.data.qpos[:3] = 0.0
    mujoco.mj_kinematics(tower.model, tower.data)
    vertices, _ = reference_mesh("hat")
    turn = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]])
    expected = vertices * shape(shape_id).scale @ turn.T
    hull_vertices, _ = mujoco_hull(tower, 0)
    np.testing.assert_allclose(hull_vertices.min(axis=0), expected.min(axis=0), atol=1e-6)
    np.testing.assert_allclose(hull_vertices.max(axis=0), expected.max(axis=0), atol=1e-6)


def test_ground_truth_features_are_scale_rotation_and_one_hot_type():
    features = ground_truth_features()
    assert features.shape == (NUM_SHAPES, 2 + 16) and features.dtype == np.float32
    np.testing.assert_allclose(features[:, 0], [s.scale for s in all_shapes()], rtol=1e-6)
    np.testing.assert_allclose(features[:, 1], [s.angle for s in all_shapes()], rtol=1e-6)
    np.testing.assert_array_equal(features[:, 2:].argmax(axis=1), [s.type_index for s in all_shapes()])
    np.testing.assert_array_equal(features[:, 2:].sum(axis=1), np.ones(NUM_SHAPES))


def test_the_original_split_is_stack_rnd_halved_into_validation_and_test_as_its_code_does():
    splits = original_splits()
    assert (len(splits.train), len(splits.val), len(splits.test)) == (405, 202, 203)
    np.testing.assert_array_equal(np.sort(np.concatenate([splits.train, splits.val, splits.test])), np.arange(NUM_SHAPES))
    membership = splits.membership(NUM_SHAPES)
    for shape_type in SHAPE_TYPES:
        of_type = [s for s in all_shapes() if s.type.name == shape_type.name]
        train_scales = {s.scale_index for s in of_type if membership[s.id] == 0}
        assert len(train_scales) == (shape_type.scales + 1) // 2
        assert not train_scales & {s.scale_index for s in of_type if membership[s.id] != 0}
    # Two of the original's scales by hand: arch scales 1, 4 and 5 train (its ids 490-499, 520-539).
    assert {s.scale_index for s in all_shapes() if s.type.name == "arch" and membership[s.id] == 0} == {1, 4, 5}


@pytest.mark.skipif(not SHARED_REFERENCE.exists(), reason="no shared reference material in this checkout")
def test_the_original_type_order_maps_its_by_type_split_onto_the_types_its_code_names():
    folder = SHARED_REFERENCE / "splits"
    ours = shapes.original_ids_to_ours()
    train_types = {shape(i).type.name for i in ours[np.load(folder / "stack_full_train.npy")]}
    test_types = {shape(i).type.name for i in ours[np.load(folder / "stack_full_test.npy")]}
    assert train_types == {"dome", "rectangle", "half_rectangle", "capsule", "triangle", "arch", "tall_triangle", "sphere"}
    assert test_types == set(TYPE_NAMES) - train_types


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
