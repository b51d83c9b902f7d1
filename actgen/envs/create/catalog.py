"""The 2,366 CREATE tools: their parameters, their ids and their ground-truth features.

The grid is the original `ToolGenerator` at `gran_factor` 1 (reference §2.3): the types in id
order, and within a type the parameters looped in the original's order (the first listed
parameter is the outer loop), so that id `i` here is tool `i` of the reference tool list and of
the reference splits. Lengths, radii and sizes are in world pixels; angles in radians.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from functools import cache

import numpy as np

ANGLE_STEP_DEG = 15
"""Gap between the angles of a tool type (15° / gran_factor, gran_factor = 1)."""

FIXED_ELASTICITIES = (0.1, 0.3, 0.5)
BOUNCY_ELASTICITIES = (0.8, 1.0, 1.2)
FIXED_ELASTICITIES_FINE = (0.1, 0.2, 0.3, 0.4, 0.5)
BOUNCY_ELASTICITIES_FINE = (0.8, 0.9, 1.0, 1.1, 1.2)
SEGMENT_LENGTHS = (6.0, 10.0, 14.0, 18.0, 22.0)
BALL_RADII = (3.0, 5.0, 7.0, 9.0)
BOX_SIDES = (5.0, 8.0, 11.0, 14.0)
POLYGON_SIZES = tuple(float(size) for size in range(3, 10))
HINGE_LENGTHS = (6.0, 12.0, 18.0, 24.0, 30.0)
HINGE_FRICTIONS = tuple(round(1.0 + 0.01 * step, 2) for step in range(11))
CONSTRAINED_LENGTHS = (12.0, 14.0, 16.0, 18.0, 20.0)
CONSTRAINED_MAX_ANGLES_DEG = (5, 20, 35, 50, 65, 80)
CONSTRAINED_FRICTIONS = (1.0, 1.05, 1.1)
SEE_SAW_MAX_ANGLES_DEG = (5, 20, 35, 50)
SEE_SAW_BALL_MASSES = (2.0, 6.0, 10.0, 14.0)
SEE_SAW_FRICTION = 1.0
CANNON_FORCES = tuple(float(force) for force in range(60, 121, 10))
FAN_FORCES = tuple(float(force) for force in range(30, 121, 15))
BELT_LENGTHS = tuple(float(length) for length in range(6, 25, 2))
BELT_VELOCITIES = (1.0, 2.0, 3.0, 4.0, 5.0, 6.0, -1.0, -2.0, -3.0, -4.0, -5.0, -6.0)
CONTAINER_SIZES = (3.0, 5.0, 7.0, 9.0, 11.0)
RAMP_FRICTION = 1.0

TOOL_TYPES = (
    "Ramp", "Trampoline", "Fixed_Ball", "Bouncy_Ball", "Fixed_Box", "Bouncy_Box",
    "Fixed_Triangle", "Bouncy_Triangle", "Fixed_Square", "Bouncy_Square",
    "Fixed_Pentagon", "Bouncy_Pentagon", "Fixed_Hexagon", "Bouncy_Hexagon",
    "Hinge", "Hinge_Constrained", "See_Saw", "Cannon", "Fan", "Belt", "Funnel", "Bucket", "no_op",
)
"""The 23 tool types, in id order (also the order of the one-hot in the ground-truth features)."""

POLYGON_SIDES = {"Triangle": 3, "Square": 4, "Pentagon": 5, "Hexagon": 6}
POLYGON_ANGLES_DEG = {
    "Triangle": tuple(range(0, 106, ANGLE_STEP_DEG)),
    "Square": (0, 15, 30, 60, 75),  # 45° is the same square as 0° turned axis-aligned: dropped
    "Pentagon": tuple(range(0, 61, ANGLE_STEP_DEG)),
    "Hexagon": tuple(range(0, 46, ANGLE_STEP_DEG)),
}

NUM_TOOLS = 2366
NO_OP_ID = NUM_TOOLS - 1

FEATURE_PARAMETERS = ("elasticity", "angle", "length", "friction", "max_angle", "ball_mass", "on_left", "force", "velocity")
"""The parameter columns of the ground-truth features (the original `to_gt`), after the one-hot."""


@dataclass(frozen=True)
class ToolSpec:
    """One tool: its type and the parameters that type varies (None where it has no such parameter)."""

    id: int
    type: str
    elasticity: float | None = None
    angle: float | None = None
    """Radians."""
    length: float | None = None
    """Length of a segment, radius of a ball, side of a box, circumradius of a polygon or container."""
    friction: float | None = None
    max_angle: float | None = None
    """Radians: how far a constrained hinge or see-saw may tilt either way."""
    on_left: bool | None = None
    ball_mass: float | None = None
    force: float | None = None
    velocity: float | None = None
    """Belt speed, px/s (positive: towards +x)."""

    @property
    def is_no_op(self) -> bool:
        return self.type == "no_op"


def _angles(degrees) -> list[float]:
    return [math.radians(angle) for angle in degrees]


def _full_turn() -> list[float]:
    return _angles(range(0, 360, ANGLE_STEP_DEG))


def _half_turn() -> list[float]:
    return _angles(range(0, 180, ANGLE_STEP_DEG))


def _type_grids() -> list[tuple[str, list[dict]]]:
    """Each type's parameter dicts, in the original loop order."""
    product = itertools.product
    grids = [
        ("Ramp", [dict(elasticity=e, angle=a, length=l, friction=RAMP_FRICTION)
                  for e, a, l in product(FIXED_ELASTICITIES, _half_turn(), SEGMENT_LENGTHS)]),
        ("Trampoline", [dict(elasticity=e, angle=a, length=l)
                        for e, a, l in product(BOUNCY_ELASTICITIES, _half_turn(), SEGMENT_LENGTHS)]),
        ("Fixed_Ball", [dict(elasticity=e, length=r) for e, r in product(FIXED_ELASTICITIES_FINE, BALL_RADII)]),
        ("Bouncy_Ball", [dict(elasticity=e, length=r) for e, r in product(BOUNCY_ELASTICITIES_FINE, BALL_RADII)]),
        ("Fixed_Box", [dict(elasticity=e, length=s) for e, s in product(FIXED_ELASTICITIES_FINE, BOX_SIDES)]),
        ("Bouncy_Box", [dict(elasticity=e, length=s) for e, s in product(BOUNCY_ELASTICITIES_FINE, BOX_SIDES)]),
    ]
    for shape, angles in POLYGON_ANGLES_DEG.items():
        for prefix, elasticities in (("Fixed", FIXED_ELASTICITIES), ("Bouncy", BOUNCY_ELASTICITIES)):
            grids.append((f"{prefix}_{shape}", [dict(angle=a, elasticity=e, length=s)
                                                for a, e, s in product(_angles(angles), elasticities, POLYGON_SIZES)]))
    grids += [
        ("Hinge", [dict(length=l, friction=f) for l, f in product(HINGE_LENGTHS, HINGE_FRICTIONS)]),
        ("Hinge_Constrained", [dict(length=l, max_angle=m, friction=f)
                               for l, m, f in product(CONSTRAINED_LENGTHS, _angles(CONSTRAINED_MAX_ANGLES_DEG), CONSTRAINED_FRICTIONS)]),
        ("See_Saw", [dict(length=l, max_angle=m, on_left=side, ball_mass=b, friction=SEE_SAW_FRICTION)
                     for l, m, side, b in product(CONSTRAINED_LENGTHS, _angles(SEE_SAW_MAX_ANGLES_DEG), (True, False), SEE_SAW_BALL_MASSES)]),
        ("Cannon", [dict(angle=a, force=f) for a, f in product(_full_turn(), CANNON_FORCES)]),
        ("Fan", [dict(angle=a, force=f) for a, f in product(_full_turn(), FAN_FORCES)]),
        ("Belt", [dict(length=l, velocity=v) for l, v in product(BELT_LENGTHS, BELT_VELOCITIES)]),
        ("Funnel", [dict(angle=a, length=s) for a, s in product(_full_turn(), CONTAINER_SIZES)]),
        ("Bucket", [dict(angle=a, length=s) for a, s in product(_full_turn(), CONTAINER_SIZES)]),
        ("no_op", [{}]),
    ]
    return grids


@cache
def tool_catalog() -> tuple[ToolSpec, ...]:
    """Every tool, indexed by id."""
    tools = []
    for tool_type, grid in _type_grids():
        first_id = len(tools)
        tools.extend(ToolSpec(id=first_id + offset, type=tool_type, **params) for offset, params in enumerate(grid))
    if len(tools) != NUM_TOOLS:
        raise AssertionError(f"the tool grid has {len(tools)} tools, expected {NUM_TOOLS}")
    return tuple(tools)


def tool(tool_id: int) -> ToolSpec:
    return tool_catalog()[int(tool_id)]


def tool_type_ids() -> np.ndarray:
    """int64 [NUM_TOOLS]: the index in TOOL_TYPES of each tool's type."""
    return np.array([TOOL_TYPES.index(spec.type) for spec in tool_catalog()], dtype=np.int64)


@cache
def ground_truth_features() -> np.ndarray:
    """float32 [NUM_TOOLS, 32]: the one-hot type (23) and the z-scored parameters (9) of every tool.

    As the original `to_gt`: a missing parameter is 0 before z-scoring, `on_left` is 1 or 0, and
    each parameter column is z-scored over all tools. The one-hot follows TOOL_TYPES (the original
    took the order of a Python set, which changes with the hash seed).
    """
    one_hot = np.eye(len(TOOL_TYPES), dtype=np.float64)[tool_type_ids()]
    params = np.array(
        [[float(getattr(spec, name) or 0.0) for name in FEATURE_PARAMETERS] for spec in tool_catalog()],
        dtype=np.float64,
    )
    spread = params.std(axis=0)
    params = (params - params.mean(axis=0)) / np.where(spread > 0, spread, 1.0)
    features = np.concatenate([one_hot, params], axis=1).astype(np.float32)
    features.flags.writeable = False
    return features
