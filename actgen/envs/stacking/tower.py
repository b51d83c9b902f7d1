"""One episode's physics: shapes dropped one by one onto the floor and left to settle (reference §6.3).

The model of an episode is built once, at its start, with every shape it may use parked below
the floor, collisions switched off. The plain engine does what the original did: the parked shapes
fall and every physics step, taken from Python, first pins them back in place. The fast engine
compensates their gravity instead, so that they stay put by themselves, and runs a settle's steps
in MuJoCo's own loop; the two give the same heights to the bit. Dropping a shape switches its
collisions and gravity on, zeroes every shape's velocity (as the original did) and places the shape's body origin above the current top
of the tower.
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np

from actgen.envs.stacking.config import PhysicsConfig, SettleConfig
from actgen.envs.stacking.mjcf import TABLE_TOP_Z, hull_name, scene_xml, slot_name
from actgen.envs.stacking.shapes import shape

DROP_GAP_FRACTION = 0.1
"""A shape is dropped with its bounding sphere this fraction of its scale below the top (`subtract_dist`)."""
EMPTY_TOP_Z = 0.0
"""The top of an empty scene (the original's, 0.5 m above the floor): only the first cylinder of an episode falls from it."""
FREE_QPOS, FREE_DOFS = 7, 6
IDENTITY_QUATERNION = (1.0, 0.0, 0.0, 0.0)


class Tower:
    """The floor and `shape_ids` (one slot each, a shape may fill several), none dropped yet.

    `buffer_size` is the side of the model's offscreen framebuffer, for the renders of the scene.
    """

    def __init__(self, shape_ids: Sequence[int], settle: SettleConfig, buffer_size: int, physics: PhysicsConfig | None = None):
        self.shapes = [shape(shape_id) for shape_id in shape_ids]
        self.settle_rule = settle
        self.fast = settle.engine == "fast"
        xml = scene_xml(self.shapes, buffer_size, physics or PhysicsConfig())
        self.model = mujoco.MjModel.from_xml_string(xml)
        self.data = mujoco.MjData(self.model)
        names = [slot_name(slot) for slot in range(len(self.shapes))]
        self.bodies = np.array([self.model.body(name).id for name in names])
        self.geoms = np.array([self.model.geom(name).id for name in names])
        """The shapes' drawn geoms, centred on their centres of mass."""
        self.colliders = [self._collision_geom(slot) for slot in range(len(self.shapes))]
        joints = [self.model.joint(name).id for name in names]
        self.qpos_address = self.model.jnt_qposadr[joints]
        self.dof_address = self.model.jnt_dofadr[joints]
        self._dofs = self.dof_address[:, None] + np.arange(FREE_DOFS)
        shape_geoms = np.flatnonzero(np.isin(self.model.geom_bodyid, self.bodies))
        for field in (self.model.geom_contype, self.model.geom_conaffinity):
            field[shape_geoms] = 0
        for field in (self.model.body_contype, self.model.body_conaffinity):
            field[self.bodies] = 0
        if not self.fast:
            self.model.body_gravcomp[self.bodies] = 0.0
        self.park_positions = self.data.qpos[self.qpos_address[:, None] + np.arange(3)].copy()
        self.dropped = np.zeros(len(self.shapes), dtype=bool)
        self.physics_steps = 0
        """Physics steps simulated so far."""
        mujoco.mj_forward(self.model, self.data)

    @property
    def num_slots(self) -> int:
        return len(self.shapes)

    def drop(self, slot: int, x: float) -> int:
        """Drop the shape of `slot` at `x` (metres) above the tower and settle; the physics steps taken."""
        self.place(slot, x)
        return self.settle()

    def place(self, slot: int, x: float) -> None:
        """Put the shape of `slot` at `x` (metres) above the tower, still, with nothing simulated yet."""
        if self.dropped[slot]:
            raise ValueError(f"slot {slot} was dropped already")
        body = self.bodies[slot]
        origin_z = self.top() + self.model.geom_rbound[self.geoms[slot]] - DROP_GAP_FRACTION * self.shapes[slot].scale
        self.data.qvel[:] = 0.0
        qpos = self.qpos_address[slot]
        self.data.qpos[qpos : qpos + FREE_QPOS] = (x, 0.0, origin_z, *IDENTITY_QUATERNION)
        # MuJoCo filters collisions per body first, then per geom.
        for field in (self.model.geom_contype, self.model.geom_conaffinity):
            field[self.colliders[slot]] = 1
        for field in (self.model.body_contype, self.model.body_conaffinity):
            field[body] = 1
        self.model.body_gravcomp[body] = 0.0
        self.dropped[slot] = True
        mujoco.mj_kinematics(self.model, self.data)

    def _collision_geom(self, slot: int) -> int:
        hull = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, hull_name(slot))
        return hull if hull >= 0 else int(self.geoms[slot])

    def settle(self) -> int:
        """Step for the settle rule (`SettleConfig`); the physics steps taken."""
        rule = self.settle_rule
        if rule.mode == "fixed" and self.fast:
            mujoco.mj_step(self.model, self.data, rule.max_steps)
            steps = rule.max_steps
        elif rule.mode == "fixed":
            for _ in range(rule.max_steps):
                self._step()
            steps = rule.max_steps
        else:
            steps = self._settle_adaptively()
        self.physics_steps += steps
        return steps

    def _settle_adaptively(self) -> int:
        rule = self.settle_rule
        still = 0
        for step in range(1, rule.max_steps + 1):
            self._step()
            speed = np.abs(self.data.qvel[self._dofs[self.dropped]]).max(initial=0.0)
            still = still + 1 if speed < rule.speed_threshold else 0
            if step >= rule.min_steps and still >= rule.still_steps:
                break
        return step

    def _step(self) -> None:
        if not self.fast:
            parked = ~self.dropped
            self.data.qpos[self.qpos_address[parked, None] + np.arange(3)] = self.park_positions[parked]
            self.data.qvel[self._dofs[parked].ravel()] = 0.0
        mujoco.mj_step(self.model, self.data)

    def origins(self) -> np.ndarray:
        """World positions of the shapes' body origins (their mesh files' origins), [slots, 3]."""
        return self.data.xpos[self.bodies]

    def centres(self) -> np.ndarray:
        """World positions of the shapes' centres of mass, [slots, 3]."""
        return self.data.geom_xpos[self.geoms]

    def orientations(self) -> np.ndarray:
        """The shapes' orientations as unit quaternions (w, x, y, z), [slots, 4]."""
        return self.data.xquat[self.bodies]

    def on_table(self) -> np.ndarray:
        """Which slots hold a dropped shape whose centre is above the floor plane (the table top of the "table" scene)."""
        return self.dropped & (self.centres()[:, 2] > TABLE_TOP_Z)

    def heights(self) -> np.ndarray:
        """Heights above the floor of the body origins of the shapes on it (the original's `z + 0.5`)."""
        return self.origins()[self.on_table(), 2] - TABLE_TOP_Z

    def top(self) -> float:
        """The highest point of the bounding spheres of the shapes on the table (`EMPTY_TOP_Z` if none)."""
        on_table = self.on_table()
        if not on_table.any():
            return EMPTY_TOP_Z
        tops = self.centres()[on_table, 2] + self.model.geom_rbound[self.geoms[on_table]]
        return float(tops.max())
