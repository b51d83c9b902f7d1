"""One episode's physics: shapes dropped one by one onto a table and left to settle (reference §6.3).

The model of an episode is built once, at its start, with every shape it may use parked below
the floor: collisions off and gravity compensated, so a parked shape stays exactly where it is
without the per-step re-pinning the original needed. Dropping a shape switches both back on and
places it above the current top of the tower.
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np

from actgen.envs.stacking.config import SettleConfig
from actgen.envs.stacking.mjcf import TABLE_TOP_Z, hull_name, scene_xml, slot_name
from actgen.envs.stacking.shapes import shape

DROP_GAP_FRACTION = 0.1
"""A shape is dropped with its bounding sphere this fraction of its scale below the top (`subtract_dist`)."""
FREE_QPOS, FREE_DOFS = 7, 6
IDENTITY_QUATERNION = (1.0, 0.0, 0.0, 0.0)


class Tower:
    """The table and `shape_ids` (one slot each, a shape may fill several), none dropped yet.

    `buffer_size` is the side of the model's offscreen framebuffer, for the renders of the scene.
    """

    def __init__(self, shape_ids: Sequence[int], settle: SettleConfig, buffer_size: int):
        self.shapes = [shape(shape_id) for shape_id in shape_ids]
        self.settle_rule = settle
        self.model = mujoco.MjModel.from_xml_string(scene_xml(self.shapes, buffer_size))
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
        self.dropped = np.zeros(len(self.shapes), dtype=bool)
        self.physics_steps = 0
        """Physics steps simulated so far."""
        mujoco.mj_forward(self.model, self.data)

    @property
    def num_slots(self) -> int:
        return len(self.shapes)

    def drop(self, slot: int, x: float) -> int:
        """Drop the shape of `slot` at `x` (metres) above the tower and settle; the physics steps taken."""
        if self.dropped[slot]:
            raise ValueError(f"slot {slot} was dropped already")
        geom, body = self.geoms[slot], self.bodies[slot]
        radius = self.model.geom_rbound[geom]
        centre_z = self.top() + radius - DROP_GAP_FRACTION * self.shapes[slot].scale
        # A mesh geom sits at its centre of mass, which MuJoCo may offset from the body frame.
        body_position = np.array([x, 0.0, centre_z]) - self.model.geom_pos[geom]
        qpos = self.qpos_address[slot]
        self.data.qpos[qpos : qpos + FREE_QPOS] = (*body_position, *IDENTITY_QUATERNION)
        dof = self.dof_address[slot]
        self.data.qvel[dof : dof + FREE_DOFS] = 0.0
        # MuJoCo filters collisions per body first, then per geom.
        for field in (self.model.geom_contype, self.model.geom_conaffinity):
            field[self.colliders[slot]] = 1
        for field in (self.model.body_contype, self.model.body_conaffinity):
            field[body] = 1
        self.model.body_gravcomp[body] = 0.0
        self.dropped[slot] = True
        return self.settle()

    def _collision_geom(self, slot: int) -> int:
        hull = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, hull_name(slot))
        return hull if hull >= 0 else int(self.geoms[slot])

    def settle(self) -> int:
        """Step until every dropped shape is still (or the step cap); the steps taken."""
        rule = self.settle_rule
        still = 0
        for step in range(1, rule.max_steps + 1):
            mujoco.mj_step(self.model, self.data)
            speed = np.abs(self.data.qvel[self._dofs[self.dropped]]).max(initial=0.0)
            still = still + 1 if speed < rule.speed_threshold else 0
            if step >= rule.min_steps and still >= rule.still_steps:
                break
        self.physics_steps += step
        return step

    def centres(self) -> np.ndarray:
        """World positions of the shapes' centres, [slots, 3]."""
        return self.data.geom_xpos[self.geoms]

    def orientations(self) -> np.ndarray:
        """The shapes' orientations as unit quaternions (w, x, y, z), [slots, 4]."""
        return self.data.xquat[self.bodies]

    def on_table(self) -> np.ndarray:
        """Which slots hold a dropped shape whose centre is above the table top (fallen shapes are below it)."""
        return self.dropped & (self.centres()[:, 2] > TABLE_TOP_Z)

    def heights(self) -> np.ndarray:
        """Heights of the centres of the shapes on the table, above the table top."""
        return self.centres()[self.on_table(), 2] - TABLE_TOP_Z

    def top(self) -> float:
        """The highest point of the bounding spheres of the shapes on the table (the table top if none)."""
        on_table = self.on_table()
        if not on_table.any():
            return TABLE_TOP_Z
        tops = self.centres()[on_table, 2] + self.model.geom_rbound[self.geoms[on_table]]
        return float(tops.max())
