"""The 810 shapes of shape stacking: their types, scales, rotations, colours and meshes.

Reference §6.1 (`poly_gen.gen_polys`): 13 mesh types and 3 MuJoCo primitives, each over a grid
of scales (`linspace(min, max, n)` times 0.8) and of rotations about the vertical axis
(`linspace(min, max, n, endpoint=False)`). Ids are stable: the mesh types in sorted order (the
original took them from `os.listdir`, so its ids depended on the filesystem), then the primitives
in the original order (sphere, capsule, cylinder), so ids 720-809 are the original ones
(the reference notes' "0-659" for the meshes miscounts: 11 types x 60 + 2 cones x 30 = 720). Within a
type, id = first id of the type + scale index * rotations + rotation index.

The original shipped the meshes as STL files; here each is generated from its name. Unit meshes
span +-1 on every axis except where the reference says +-2 (arch, half and horizontal rectangle
in x; rectangle and tall triangle in z). Prisms are extruded along y from a profile in the x-z
plane, the plane the fixed camera looks at. MuJoCo collides meshes as their convex hulls, as the
original did (the arch and the hat collide as their hulls).
"""

from __future__ import annotations

import colorsys
from dataclasses import dataclass
from functools import cache

import numpy as np

SCALE_FACTOR = 0.8
"""Every scale of the grid is multiplied by this (reference §6.1)."""
COLOUR_SEED = 42
"""Seed of the shapes' colours (the original drew them from RandomState(42); ours differ)."""
COLOUR_SATURATION = (0.5, 1.0)
COLOUR_VALUE = (0.5, 1.0)
"""Colours are HSV with uniform hue and these ranges of saturation and value (reference §6.1)."""
CONE_SEGMENTS = 10
CONE_HIRES_SEGMENTS = 40
ROUND_PROFILE_SEGMENTS = 24
"""Segments of the curved profiles (dome, arch opening)."""


@dataclass(frozen=True)
class ShapeType:
    name: str
    primitive: str | None
    """The MuJoCo geom type of a primitive ("sphere", "capsule", "cylinder"), None for a mesh."""
    scale_range: tuple[float, float]
    scales: int
    angle_range: tuple[float, float]
    angles: int

    @property
    def count(self) -> int:
        return self.scales * self.angles

    def scale_values(self) -> np.ndarray:
        return np.linspace(*self.scale_range, self.scales) * SCALE_FACTOR

    def angle_values(self) -> np.ndarray:
        return np.linspace(*self.angle_range, self.angles, endpoint=False)


HALF_TURN = (0.0, np.pi)
FULL_TURN = (0.0, 2 * np.pi)
EIGHTH_TURN = (0.0, np.pi / 4)
NO_TURN = (0.0, 0.0)

MESH_TYPES = sorted(
    [
        ShapeType("middle_triangle", None, (0.1, 0.5), 6, HALF_TURN, 10),
        ShapeType("hat", None, (0.1, 0.5), 6, HALF_TURN, 10),
        ShapeType("horizontal_rectangle", None, (0.1, 0.5), 6, HALF_TURN, 10),
        ShapeType("arch", None, (0.1, 0.5), 6, HALF_TURN, 10),
        ShapeType("triangle", None, (0.1, 0.5), 6, FULL_TURN, 10),
        ShapeType("tall_triangle", None, (0.1, 0.3), 6, FULL_TURN, 10),
        ShapeType("dome", None, (0.2, 0.6), 6, HALF_TURN, 10),
        ShapeType("tetrahedron", None, (0.1, 0.6), 10, EIGHTH_TURN, 6),
        ShapeType("cube", None, (0.1, 0.6), 10, EIGHTH_TURN, 6),
        ShapeType("rectangle", None, (0.1, 0.3), 10, HALF_TURN, 6),
        ShapeType("half_rectangle", None, (0.1, 0.6), 10, HALF_TURN, 6),
        ShapeType("cone", None, (0.1, 0.6), 30, NO_TURN, 1),
        ShapeType("cone-hires", None, (0.1, 0.6), 30, NO_TURN, 1),
    ],
    key=lambda shape_type: shape_type.name,
)
PRIMITIVE_TYPES = [
    ShapeType("sphere", "sphere", (0.1, 0.8), 30, NO_TURN, 1),
    ShapeType("capsule", "capsule", (0.1, 0.4), 30, NO_TURN, 1),
    ShapeType("cylinder", "cylinder", (0.1, 0.6), 30, NO_TURN, 1),
]
SHAPE_TYPES = MESH_TYPES + PRIMITIVE_TYPES
TYPE_NAMES = [shape_type.name for shape_type in SHAPE_TYPES]
NUM_SHAPES = sum(shape_type.count for shape_type in SHAPE_TYPES)


@dataclass(frozen=True)
class Shape:
    id: int
    type: ShapeType
    type_index: int
    scale_index: int
    scale: float
    angle: float
    """Rotation about the vertical axis, radians."""
    rgba: tuple[float, float, float, float]

    @property
    def name(self) -> str:
        return f"shape{self.id}"


@cache
def all_shapes() -> tuple[Shape, ...]:
    """Every shape, indexed by id."""
    colours = _colours(NUM_SHAPES)
    shapes = []
    for type_index, shape_type in enumerate(SHAPE_TYPES):
        for scale_index, scale in enumerate(shape_type.scale_values()):
            for angle in shape_type.angle_values():
                shape_id = len(shapes)
                shapes.append(Shape(shape_id, shape_type, type_index, scale_index, float(scale), float(angle), colours[shape_id]))
    return tuple(shapes)


def shape(shape_id: int) -> Shape:
    return all_shapes()[int(shape_id)]


def type_ids(name: str) -> np.ndarray:
    """The ids of every shape of one type, in id order."""
    return np.array([s.id for s in all_shapes() if s.type.name == name], dtype=np.int64)


def ground_truth_features() -> np.ndarray:
    """[scale, rotation angle, one-hot type] of every shape (reference: `--gt-embs`): float32 [810, 18]."""
    features = np.zeros((NUM_SHAPES, 2 + len(SHAPE_TYPES)), dtype=np.float32)
    for s in all_shapes():
        features[s.id, 0] = s.scale
        features[s.id, 1] = s.angle
        features[s.id, 2 + s.type_index] = 1.0
    return features


def _colours(count: int) -> list[tuple[float, float, float, float]]:
    rng = np.random.default_rng(COLOUR_SEED)
    hue = rng.uniform(0.0, 1.0, count)
    saturation = rng.uniform(*COLOUR_SATURATION, count)
    value = rng.uniform(*COLOUR_VALUE, count)
    return [(*(float(c) for c in colorsys.hsv_to_rgb(h, s, v)), 1.0) for h, s, v in zip(hue, saturation, value)]


@dataclass(frozen=True)
class Mesh:
    """A closed triangle mesh; `faces` is None for a convex solid (MuJoCo takes the hull of the vertices)."""

    vertices: np.ndarray
    faces: np.ndarray | None = None


@cache
def unit_mesh(type_name: str) -> Mesh:
    """The mesh of a type at scale 1."""
    return _MESH_BUILDERS[type_name]()


def _box(half_x: float, half_y: float, half_z: float) -> Mesh:
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=np.float64)
    return Mesh(corners * [half_x, half_y, half_z])


def _prism(profile_xz: np.ndarray, half_y: float = 1.0) -> Mesh:
    """A convex profile in the x-z plane extruded along y."""
    front = np.column_stack([profile_xz[:, 0], np.full(len(profile_xz), -half_y), profile_xz[:, 1]])
    back = front * [1, -1, 1]
    return Mesh(np.concatenate([front, back]))


def _cone(segments: int) -> Mesh:
    angles = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    base = np.column_stack([np.cos(angles), np.sin(angles), np.full(segments, -1.0)])
    return Mesh(np.concatenate([base, [[0.0, 0.0, 1.0]]]))


def _tetrahedron() -> Mesh:
    """An equilateral triangle on the table (z = -1) and its apex above its centre."""
    angles = np.pi / 2 + np.arange(3) * 2 * np.pi / 3
    base = np.column_stack([np.cos(angles), np.sin(angles), np.full(3, -1.0)])
    return Mesh(np.concatenate([base, [[0.0, 0.0, 1.0]]]))


def _dome() -> Mesh:
    """A half cylinder lying on its flat face: a semicircle of radius 1 in the x-z plane."""
    angles = np.linspace(0, np.pi, ROUND_PROFILE_SEGMENTS + 1)
    return _prism(np.column_stack([np.cos(angles), np.sin(angles)]))


def _extruded_columns(x: np.ndarray, bottom: np.ndarray, top: np.ndarray, half_y: float = 1.0) -> Mesh:
    """A solid whose section at each x (increasing) runs from `bottom` to `top` in z, extruded along y.

    The profile is cut into vertical strips between consecutive x samples, each a convex
    quadrilateral, which closes the mesh for profiles that are not convex: the arch (a curved
    opening underneath) and the hat (a crown on a brim).
    """
    n = len(x)
    vertices = []
    for y in (-half_y, half_y):
        vertices += [[xi, y, zi] for xi, zi in zip(x, bottom)]
        vertices += [[xi, y, zi] for xi, zi in zip(x, top)]
    front_bottom, front_top, back_bottom, back_top = (np.arange(n) + k * n for k in range(4))
    faces = []
    for i in range(n - 1):
        j = i + 1
        faces += [[front_bottom[i], front_bottom[j], front_top[j]], [front_bottom[i], front_top[j], front_top[i]]]
        faces += [[back_bottom[i], back_top[j], back_bottom[j]], [back_bottom[i], back_top[i], back_top[j]]]
        faces += [[front_top[i], front_top[j], back_top[j]], [front_top[i], back_top[j], back_top[i]]]
        faces += [[front_bottom[i], back_bottom[j], front_bottom[j]], [front_bottom[i], back_bottom[i], back_bottom[j]]]
    left = [front_bottom[0], front_top[0], back_top[0], back_bottom[0]]
    right = [front_bottom[-1], back_bottom[-1], back_top[-1], front_top[-1]]
    for quad in (left, right):
        faces += [[quad[0], quad[1], quad[2]], [quad[0], quad[2], quad[3]]]
    return Mesh(np.array(vertices, dtype=np.float64), np.array(faces, dtype=np.int64))


def _arch() -> Mesh:
    """A 4 x 2 x 2 block with a semicircular opening of radius 1 underneath."""
    angles = np.linspace(np.pi, 0, ROUND_PROFILE_SEGMENTS + 1)
    x = np.concatenate([[-2.0], np.cos(angles), [2.0]])
    bottom = np.concatenate([[-1.0], np.sin(angles) - 1.0, [-1.0]])
    return _extruded_columns(x, bottom, np.ones_like(x))


def _hat() -> Mesh:
    """A hat seen from the side: a 2 x 2 x 0.5 brim under a crown 1 to 1.2 wide and 1.5 tall."""
    x = np.array([-1.0, -0.6, -0.5, 0.5, 0.6, 1.0])
    top = np.array([-0.5, -0.5, 1.0, 1.0, -0.5, -0.5])
    return _extruded_columns(x, np.full_like(x, -1.0), top)


_MESH_BUILDERS = {
    "arch": _arch,
    "cone": lambda: _cone(CONE_SEGMENTS),
    "cone-hires": lambda: _cone(CONE_HIRES_SEGMENTS),
    "cube": lambda: _box(1, 1, 1),
    "dome": _dome,
    "half_rectangle": lambda: _box(2, 1, 0.5),
    "hat": _hat,
    "horizontal_rectangle": lambda: _box(2, 1, 1),
    "middle_triangle": lambda: _prism(np.array([[-1.0, -1.0], [1.0, -1.0], [0.0, 1.0]])),
    "rectangle": lambda: _box(1, 1, 2),
    "tall_triangle": lambda: _prism(np.array([[-1.0, -2.0], [1.0, -2.0], [-1.0, 2.0]])),
    "tetrahedron": _tetrahedron,
    "triangle": lambda: _prism(np.array([[-1.0, -1.0], [1.0, -1.0], [-1.0, 1.0]])),
}
