"""The 810 shapes of shape stacking: their types, scales, rotations, colours and meshes.

Reference §6.1 (`poly_gen.gen_polys`): 13 mesh types and 3 MuJoCo primitives, each over a grid
of scales (`linspace(min, max, n)` times 0.8) and of rotations about the vertical axis
(`linspace(min, max, n, endpoint=False)`). Ids are stable: the mesh types in sorted order (the
original took them from `os.listdir`, so its ids depended on the filesystem), then the primitives
in the original order (sphere, capsule, cylinder), so ids 720-809 are the original ones
(the reference notes' "0-659" for the meshes miscounts: 11 types x 60 + 2 cones x 30 = 720). Within a
type, id = first id of the type + scale index * rotations + rotation index.

The meshes are the original's (its 13 STL files as vertex and triangle lists,
`actgen/data/stacking/meshes.json`), in its unit coordinates: the body origin of a shape is the
file's origin (the hat's is at its base, the dome's at its middle), which is what heights are
measured from. MuJoCo collides meshes as their convex hulls, as the original did (the arch
collides as its hull). The original's ids follow its file system's order of the mesh files;
`ORIGINAL_TYPE_ORDER` recovers that order and `original_ids_to_ours` maps its ids to these.
"""

from __future__ import annotations

import colorsys
import json
from dataclasses import dataclass
from functools import cache
from importlib import resources

import numpy as np

SCALE_FACTOR = 0.8
"""Every scale of the grid is multiplied by this (reference §6.1)."""
COLOUR_SEED = 42
"""Seed of the shapes' colours (the original drew them from RandomState(42); ours differ)."""
COLOUR_SATURATION = (0.5, 1.0)
COLOUR_VALUE = (0.5, 1.0)
"""Colours are HSV with uniform hue and these ranges of saturation and value (reference §6.1)."""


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


ORIGINAL_TYPE_ORDER = (
    "middle_triangle", "hat", "triangle", "tall_triangle", "horizontal_rectangle", "dome", "cone-hires",
    "cone", "tetrahedron", "arch", "rectangle", "half_rectangle", "cube", "sphere", "capsule", "cylinder",
)
"""The order of the types in the original's shape list, so in its ids (`os.listdir` of its mesh folder there).

Read from its `stack_full` split files, which list each type's ids type by type in an order its
code names (train: dome, rectangle, half_rectangle, capsule, triangle, arch, tall_triangle, sphere;
test: hat, cylinder, tetrahedron, ...): each type's ids there are one contiguous block, which
places every type. The blocks' structure in `stack_rnd` (a type's train ids are whole scales, runs
of 10, 6 or 1 rotations) agrees with it for all 16 types."""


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


def original_ids_to_ours() -> np.ndarray:
    """`ours[original_id]`: the id here of the shape the original numbered `original_id`, int64 [810]."""
    first = {name: int(type_ids(name)[0]) for name in TYPE_NAMES}
    ours = []
    for name in ORIGINAL_TYPE_ORDER:
        ours.extend(range(first[name], first[name] + _type(name).count))
    return np.array(ours, dtype=np.int64)


def _type(name: str) -> ShapeType:
    return SHAPE_TYPES[TYPE_NAMES.index(name)]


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
    """A closed triangle mesh in the original's unit coordinates (the body origin is the file's origin)."""

    vertices: np.ndarray
    faces: np.ndarray


NON_CONVEX_TYPES = frozenset({"arch"})
"""Mesh types that are not their own convex hull (the arch's opening); MuJoCo collides every mesh as its hull."""


@cache
def unit_mesh(type_name: str) -> Mesh:
    """The original's mesh of a type at scale 1 (`actgen/data/stacking/meshes.json`, read from its STL files)."""
    entry = _original_meshes()[type_name]
    return Mesh(np.array(entry["vertices"], dtype=np.float64), np.array(entry["faces"], dtype=np.int64))


@cache
def _original_meshes() -> dict:
    return json.loads(resources.files("actgen.data").joinpath("stacking", "meshes.json").read_text())
