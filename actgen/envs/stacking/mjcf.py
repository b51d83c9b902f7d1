"""MJCF models of shape stacking: the table scene with an episode's shapes, and one shape alone.

Reference §6.2 (`stack_xml.XML`) gives the physics, the default here: time step 0.01 s, MuJoCo's
default Euler integrator, Newton solver and pyramidal friction cones; condim 6 and friction
"2 2 0.25" (sliding, torsional, rolling) on every shape; an infinite floor plane at z = -0.5 and
invisible walls at x = -3 and y = -4 (the original's "right" wall sits on its left one); a matte
material with emission 0.25. `PhysicsConfig` names the deliberate departures (a lower rolling
friction; a finite table on a room floor). On purpose, whatever the physics: the fixed camera looks
from -y (the original looked from +y), so world x runs left to right in the image, and images are
the right way up (the original policy saw them upside down).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from actgen.envs.stacking.config import PhysicsConfig
from actgen.envs.stacking.shapes import NON_CONVEX_TYPES, Shape, unit_mesh

TIMESTEP = 0.01
SLIDING_FRICTION, TORSIONAL_FRICTION = 2.0, 2.0
FLOOR_FRICTION = "2 2 0.25"
"""The room floor of the "table" scene: MuJoCo uses the larger coefficient of the two geoms in
contact, so a ball that lands there stops instead of holding every later settle to its step cap."""
CONDIM = 6
EMISSION = 0.25
TABLE_TOP_Z = -0.5
"""The height of the floor plane (the "table" scene's table top); heights are measured from it."""
ORIGINAL_FLOOR_SIZE = (4.0, 2.0)
"""The drawn extent of the original's floor plane (it collides as an infinite plane)."""
ORIGINAL_FLOOR_RGBA = "0.9 0.9 0.9 1"
WALL_HALF_SIZES = ((0.1, 2.0, 4.0), (0.1, 2.0, 4.0), (4.0, 0.1, 4.0))
WALL_POSITIONS = ((-3.0, -1.0, 0.0), (-3.0, -1.0, 0.0), (0.0, -4.0, 2.0))
"""The original's invisible walls: left, "right" (at the left one's place, as in the original) and back."""
TABLE_HALF_SIZE = (2.0, 1.0, 0.5)
"""Half extents of the table block: x from -2 to 2 holds the action range [-1, 1] and both cylinders."""
FLOOR_Z = TABLE_TOP_Z - 2 * TABLE_HALF_SIZE[2]
PARK_SPACING = 3.0
"""Shapes not dropped yet wait below the floor, shape i at z = -3 (i + 1) (reference §6.3)."""
CAMERA_POSITION = (0.0, -6.0, 1.7)
"""The fixed camera, level, looking along +y (field of view 45 degrees): at y = 0 it sees x in
[-2.49, 2.49] (the whole table) and z from 0.29 m below the table top to 4.69 m above it, room
for the towers the scripted policy builds (the original: (0, 7, 2), looking along -y)."""
LIGHT_POSITIONS = ((0.0, -4.0, 4.0), (0.0, -4.0, 1.0))
LIGHT_DIFFUSE = 1.5
TABLE_RGBA = "0.55 0.42 0.3 1"
FLOOR_RGBA = "0.25 0.25 0.27 1"
SHADOW_SIZE = 0
"""No shadow maps: a software (llvmpipe) renderer spends 20 ms a frame on MuJoCo's default 4096 px map."""
SCENE_SAMPLES = 0
"""No multisampling of the table scene's frames: MuJoCo's default of 4 samples quadruples a software render's cost."""
SHAPE_SAMPLES = 4
"""Multisampling of the dataset's pictures, in which a small shape seen from afar covers a pixel or two."""
FLOOR_HALF_SIZE = 10.0
FLOOR_TILE = 2.0
"""MuJoCo draws a plane as tiles of this size; its default of 0.1 m made the floor most of a frame's cost."""
FIXED_CAMERA = "fixed"
HIDDEN_GROUP = 3
"""Geoms in this group are not drawn (MuJoCo draws groups 0-2 by default)."""


def scene_xml(shapes: Sequence[Shape], buffer_size: int, physics: PhysicsConfig) -> str:
    """The table scene with `shapes` parked below the floor, gravity compensated.

    The shapes' collisions are compiled on (MuJoCo prepares a mesh's collision data only for a geom
    that can collide: a cube compiled without collisions then rests on a single corner); the
    `Tower` switches them off until each shape is dropped.

    `buffer_size` is the side of the offscreen framebuffer (at least the largest render).
    """
    friction = f'friction="{SLIDING_FRICTION} {TORSIONAL_FRICTION} {physics.rolling_friction}"'
    bodies = "\n    ".join(_parked_body(shape, slot, friction) for slot, shape in enumerate(shapes))
    lights = "\n".join(f'<light pos="{_vector(p)}" dir="0 1 0" diffuse="{LIGHT_DIFFUSE} {LIGHT_DIFFUSE} {LIGHT_DIFFUSE}"/>' for p in LIGHT_POSITIONS)
    return f"""<mujoco model="stacking">
  <compiler angle="radian"/>
  <option timestep="{TIMESTEP}"/>
  {_visual(buffer_size, SCENE_SAMPLES)}
  <asset>
    {_assets(shapes)}
  </asset>
  <worldbody>
    {lights}
    <camera name="{FIXED_CAMERA}" pos="{_vector(CAMERA_POSITION)}" xyaxes="1 0 0 0 0 1"/>
    {_ground(physics.scene)}
    {bodies}
  </worldbody>
</mujoco>"""


def _ground(scene: str) -> str:
    if scene == "table":
        x, y, z = TABLE_HALF_SIZE
        return (
            f'<geom name="floor" type="plane" size="{FLOOR_HALF_SIZE} {FLOOR_HALF_SIZE} {FLOOR_TILE}" pos="0 0 {FLOOR_Z}" '
            f'rgba="{FLOOR_RGBA}" friction="{FLOOR_FRICTION}"/>\n    '
            f'<geom name="table" type="box" size="{x} {y} {z}" pos="0 0 {TABLE_TOP_Z - z}" rgba="{TABLE_RGBA}"/>'
        )
    walls = "\n    ".join(
        f'<geom name="wall{i}" type="box" size="{_vector(size)}" pos="{_vector(position)}" group="{HIDDEN_GROUP}" rgba="0 0 0 0"/>'
        for i, (size, position) in enumerate(zip(WALL_HALF_SIZES, WALL_POSITIONS))
    )
    width, depth = ORIGINAL_FLOOR_SIZE
    return f'{walls}\n    <geom name="floor" type="plane" size="{width} {depth} {FLOOR_TILE}" pos="0 0 {TABLE_TOP_Z}" rgba="{ORIGINAL_FLOOR_RGBA}"/>'


def single_shape_xml(shape: Shape, buffer_size: int) -> str:
    """One shape at the origin, with nothing else (the action-dataset scene, reference §6.4)."""
    return f"""<mujoco model="{shape.name}">
  <compiler angle="radian"/>
  {_visual(buffer_size, SHAPE_SAMPLES)}
  <asset>
    {_assets([shape])}
  </asset>
  <worldbody>
    <light pos="0 0 4" dir="0 0 -1" diffuse="0.6 0.6 0.6"/>
    <body name="{slot_name(0)}">
      {_geoms(shape, 0, "", collisions=False)}
    </body>
  </worldbody>
</mujoco>"""


def _visual(buffer_size: int, samples: int) -> str:
    return (
        f'<visual><global offwidth="{buffer_size}" offheight="{buffer_size}"/>'
        f'<quality shadowsize="{SHADOW_SIZE}" offsamples="{samples}"/></visual>'
    )


def slot_name(slot: int) -> str:
    """The name of the body, free joint and geom of the shape in `slot` (a shape may fill two slots)."""
    return f"slot{slot}"


def hull_name(slot: int) -> str:
    """The name of the collision geom of a non-convex shape in `slot` (its geom `slot_name` is then only drawn)."""
    return f"slot{slot}-hull"


def _assets(shapes: Sequence[Shape]) -> str:
    parts = []
    for shape in {shape.id: shape for shape in shapes}.values():
        parts.append(f'<material name="{shape.name}" rgba="{_vector(shape.rgba)}" specular="0" shininess="0" emission="{EMISSION}"/>')
        if shape.type.primitive is None:
            mesh = unit_mesh(shape.type.name)
            vertices = " ".join(f"{v:.12g}" for v in (mesh.vertices * shape.scale).ravel())
            faces = " ".join(str(i) for i in mesh.faces.ravel())
            parts.append(f'<mesh name="{shape.name}" vertex="{vertices}" face="{faces}"/>')
            if shape.type.name in NON_CONVEX_TYPES:
                parts.append(f'<mesh name="{shape.name}-hull" vertex="{vertices}"/>')
    return "\n    ".join(parts)


def _geoms(shape: Shape, slot: int, friction: str, collisions: bool) -> str:
    """The shape's geom; a non-convex mesh also gets an invisible massless hull that does its collisions.

    MuJoCo collides a mesh as its convex hull either way, but finds only one contact point between
    a non-convex mesh and a box, so arches and hats rocked on the table for ever.
    """
    rotation = f'quat="{_vector((np.cos(shape.angle / 2), 0.0, 0.0, np.sin(shape.angle / 2)))}"'
    physics = f'condim="{CONDIM}" {friction}'
    if shape.type.primitive is not None:
        form = f'type="{shape.type.primitive}" size="{shape.scale:.6g} {shape.scale:.6g}"'
        return f'<geom name="{slot_name(slot)}" {form} {rotation} material="{shape.name}" {physics}/>'
    geom = f'<geom name="{slot_name(slot)}" type="mesh" mesh="{shape.name}" {rotation} material="{shape.name}" {physics}/>'
    if shape.type.name not in NON_CONVEX_TYPES or not collisions:
        return geom
    hull = f'<geom name="{hull_name(slot)}" type="mesh" mesh="{shape.name}-hull" {rotation} density="0" group="{HIDDEN_GROUP}" {physics}/>'
    return geom + hull


def _parked_body(shape: Shape, slot: int, friction: str) -> str:
    return (
        f'<body name="{slot_name(slot)}" pos="0 0 {park_z(slot)}" gravcomp="1">'
        f'<freejoint name="{slot_name(slot)}"/>{_geoms(shape, slot, friction, collisions=True)}</body>'
    )


def park_z(slot: int) -> float:
    """The height at which the shape of `slot` waits until it is dropped."""
    return -PARK_SPACING * (slot + 1)


def _vector(values: Sequence[float]) -> str:
    return " ".join(f"{float(v):.6g}" for v in values)
