"""Shape stacking as a gymnasium env (`actgen/Stacking-v0`): the paper's `StackEnvSimplestMoving`.

Two identical cylinders stand at random on the floor (reference §6.3, MovingShapes). Each episode
offers a set of shapes (20 by default); each step drops one of them at a chosen x above the
current top of the tower, or chooses to stop, and lets the simulation settle (every step, as the
original: a stop or a repeat settles too). Dropping a shape that was dropped already does nothing
else. After 10 steps, or on stop, the episode ends and the only
reward is paid: half the mean height of the shapes high on the tower plus half the height of the
highest one. `info["score"]` is the final tower height: the height above the floor of the highest
shape's body origin, the cylinders included (the original `ep_final_height`, max z + 0.5). The 10 steps are
the task's budget, not a time limit: the reward is paid when they are spent, so the episode is
`terminated` then, never `truncated`.

The action is `{"index": Discrete(K + 1), "x": Box(-1, 1, (1,))}`: index K (one past the set)
stops; x is the drop position in metres, the original's units.

The state observation (`observation="state"`, for CPU-sized training) describes the tower, never a
shape's parameters: the pose of each cylinder and of each dropped shape, oldest drop first, and
last the ids of the dropped shapes, by which the policy describes each with the same embedding it
chooses shapes by (`EnvSpec.observed_actions`).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from actgen.envs.action_sets import ActionSetSampler, UniformSets
from actgen.envs.stacking.config import PhysicsConfig, SettleConfig
from actgen.envs.stacking.mjcf import FIXED_CAMERA, TABLE_TOP_Z
from actgen.envs.stacking.rendering import SceneRenderer, fixed_camera
from actgen.envs.stacking.shapes import NUM_SHAPES, type_ids
from actgen.envs.stacking.tower import Tower

DEFAULT_SET_SIZE = 20
"""Shapes available per episode (the reference's `action_set_size`)."""
CYLINDER_IDS = type_ids("cylinder")[18:21]
"""The scene's two identical cylinders are one of these (ids 798-800, radius 0.33-0.36 m; reference §6.3)."""
CYLINDER_CENTRE_RANGE = (-0.2, 0.2)
CYLINDER_GAP_RANGE = (1.0, 1.6)
"""The cylinders stand at c -+ g / 2, with c and g uniform in these ranges (metres)."""
SCENE_SLOTS = 2
"""Model slots 0 and 1 hold the cylinders; slot SCENE_SLOTS + i holds the set's shape i."""
MEAN_HEIGHT_MIN_Z = 0.0
"""Shapes whose body origin is above this world z (0.5 m above the floor) count in the reward's mean term."""
MEAN_WEIGHT, MAX_WEIGHT = 0.5, 0.5
GRAY_WEIGHTS = np.array([0.299, 0.587, 0.114])
"""ITU-R BT.601 luma, as OpenCV's RGB-to-gray that the original's `wrap_deepmind` used."""
STATE_FEATURES = 8
"""Per slot of the state observation: used (0/1), centre x, y, height above the table, quaternion w, x, y, z."""
NO_SHAPE = -1
"""The id of a drop slot of the state observation that no shape has filled yet."""
STATE_POSITION_BOUND = 10.0
"""Positions in the state are clipped to +-10 m (only a shape rolling away on the floor gets that far)."""


def final_reward(heights: np.ndarray) -> float:
    """The reward at the end of an episode, from the heights above the floor of the shapes on it (reference §6.3):
    half the mean world z of the origins above z = 0, plus half the highest height."""
    if len(heights) == 0:
        return 0.0
    z = heights + TABLE_TOP_Z
    high = z[z > MEAN_HEIGHT_MIN_Z]
    mean_term = float(high.mean()) if len(high) else 0.0
    return MEAN_WEIGHT * mean_term + MAX_WEIGHT * float(heights.max())


def tower_height(heights: np.ndarray) -> float:
    """The score: the height of the highest body origin above the floor (0 with nothing on it)."""
    return float(heights.max()) if len(heights) else 0.0


def grayscale(rgb: np.ndarray) -> np.ndarray:
    """uint8 [H, W] luma of an RGB image [H, W, 3]."""
    return np.rint(rgb @ GRAY_WEIGHTS).astype(np.uint8)


def observation_space(observation: str, frame_stack: int, image_size: int, max_drops: int) -> gym.spaces.Box:
    """The observation space of a `StackingEnv` with these settings."""
    if observation == "image":
        return gym.spaces.Box(0, 255, (frame_stack, image_size, image_size), dtype=np.uint8)
    return _state_space(max_drops)


def _state_space(max_drops: int) -> gym.spaces.Box:
    slots = SCENE_SLOTS + max_drops
    per_slot_low = [0.0, *[-STATE_POSITION_BOUND] * 3, *[-1.0] * 4]
    per_slot_high = [1.0, *[STATE_POSITION_BOUND] * 3, *[1.0] * 4]
    low = np.array(per_slot_low * slots + [0.0] + [NO_SHAPE] * max_drops, dtype=np.float32)
    high = np.array(per_slot_high * slots + [1.0] + [NUM_SHAPES - 1] * max_drops, dtype=np.float32)
    return gym.spaces.Box(low, high, dtype=np.float32)


class StackingEnv(gym.Env):
    """Build the tallest tower from the episode's shapes, dropping them one at a time.

    By default each episode's set is 20 shapes drawn uniformly from all 810 (the suite passes a
    sampler over a split's shapes instead); `reset(options={"action_set": ids})` sets it for one
    episode. `observation="image"` gives uint8 [frame_stack, image_size, image_size] grayscale
    frames of the fixed camera, the newest last; `"state"` gives float32 [(2 + max_drops) x
    STATE_FEATURES + 1 + max_drops]: the poses of the two cylinders and of the dropped shapes in
    the order they were dropped (zeros for drops still to come), the fraction of steps used, and
    the dropped shapes' ids in the same order (NO_SHAPE for drops still to come).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 2}

    def __init__(
        self,
        action_sampler: ActionSetSampler | None = None,
        observation: str = "image",
        frame_stack: int = 4,
        image_size: int = 84,
        max_drops: int = 10,
        settle: SettleConfig | None = None,
        physics: PhysicsConfig | None = None,
        render_mode: str | None = None,
        render_size: int = 256,
    ):
        if observation not in ("image", "state"):
            raise ValueError(f"observation must be 'image' or 'state', not {observation!r}")
        self.sampler = action_sampler or UniformSets(np.arange(NUM_SHAPES), DEFAULT_SET_SIZE)
        self.set_size = self.sampler.set_size
        self.observation_kind = observation
        self.frame_stack = frame_stack
        self.image_size = image_size
        self.max_drops = max_drops
        self.settle_rule = settle or SettleConfig()
        self.physics = physics or PhysicsConfig()
        self.render_mode = render_mode
        self.render_size = render_size
        self.action_space = gym.spaces.Dict(
            {"index": gym.spaces.Discrete(self.set_size + 1), "x": gym.spaces.Box(-1.0, 1.0, (1,), dtype=np.float32)}
        )
        self.observation_space = observation_space(observation, frame_stack, image_size, max_drops)
        self._observer: SceneRenderer | None = None
        self._viewer: SceneRenderer | None = None
        self._camera = None
        self.tower: Tower | None = None
        self.action_set = np.zeros(self.set_size, dtype=np.int64)
        self.dropped_slots: list[int] = []
        """Model slots of the shapes dropped this episode, in the order they were dropped."""
        self.frames = np.zeros((frame_stack, image_size, image_size), dtype=np.uint8)
        self.steps = 0
        self.repeats = 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self.action_set = self._episode_set(options or {})
        rng = self.np_random
        cylinder = int(rng.choice(CYLINDER_IDS))
        centre = rng.uniform(*CYLINDER_CENTRE_RANGE)
        gap = rng.uniform(*CYLINDER_GAP_RANGE)
        buffer_size = max(self.image_size, self.render_size if self.render_mode else 0)
        self.tower = Tower([cylinder, cylinder, *self.action_set], self.settle_rule, buffer_size, self.physics)
        self.tower.place(0, centre - gap / 2)
        self.tower.place(1, centre + gap / 2)
        self.tower.settle()
        self._camera = fixed_camera(self.tower.model, FIXED_CAMERA)
        self.steps = 0
        self.repeats = 0
        self.dropped_slots = []
        for renderer in (self._observer, self._viewer):
            if renderer is not None:
                renderer.use_model(self.tower.model)
        if self.observation_kind == "image":
            self.frames[:] = self._frame()
        return self._observe(), self._info()

    def step(self, action):
        index = int(action["index"])
        if not 0 <= index <= self.set_size:
            raise ValueError(f"action index {index} is outside [0, {self.set_size}] ({self.set_size} stops)")
        stop = index == self.set_size
        if not stop:
            slot = SCENE_SLOTS + index
            if self.tower.dropped[slot]:
                self.repeats += 1
            else:
                self.tower.place(slot, float(np.clip(np.asarray(action["x"]).reshape(-1)[0], -1.0, 1.0)))
                self.dropped_slots.append(slot)
        # The original settles after every step, a stop or a repeat too (the tower may still be moving).
        self.tower.settle()
        self.steps += 1
        terminated = stop or self.steps >= self.max_drops
        if self.observation_kind == "image":
            self.frames[:-1] = self.frames[1:]
            self.frames[-1] = self._frame()
        info = self._info()
        reward = 0.0
        if terminated:
            heights = self.tower.heights()
            reward = final_reward(heights)
            info["score"] = tower_height(heights)
        return self._observe(), reward, terminated, False, info

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if self._viewer is None:
            self._viewer = self._make_renderer(self.render_size)
        return self._viewer.render(self.tower.data, self._camera)

    def close(self) -> None:
        for renderer in (self._observer, self._viewer):
            if renderer is not None:
                renderer.close()
        self._observer = self._viewer = None

    def _episode_set(self, options: dict[str, Any]) -> np.ndarray:
        if "action_set" not in options:
            return self.sampler.sample(self.np_random)
        ids = np.asarray(options["action_set"], dtype=np.int64).copy()
        if ids.shape != (self.set_size,) or ids.min() < 0 or ids.max() >= NUM_SHAPES:
            raise ValueError(f"action_set must hold {self.set_size} shape ids in [0, {NUM_SHAPES})")
        return ids

    def _make_renderer(self, size: int) -> SceneRenderer:
        renderer = SceneRenderer(size, size)
        renderer.use_model(self.tower.model)
        return renderer

    def _frame(self) -> np.ndarray:
        if self._observer is None:
            self._observer = self._make_renderer(self.image_size)
        return grayscale(self._observer.render(self.tower.data, self._camera))

    def _observe(self) -> np.ndarray:
        if self.observation_kind == "image":
            return self.frames.copy()
        tower = self.tower
        shown = [*range(SCENE_SLOTS), *self.dropped_slots]
        slots = np.zeros((SCENE_SLOTS + self.max_drops, STATE_FEATURES), dtype=np.float32)
        slots[: len(shown), 0] = 1.0
        centres = tower.centres()[shown] - [0.0, 0.0, TABLE_TOP_Z]
        slots[: len(shown), 1:4] = np.clip(centres, -STATE_POSITION_BOUND, STATE_POSITION_BOUND)
        slots[: len(shown), 4:8] = tower.orientations()[shown]
        ids = np.full(self.max_drops, NO_SHAPE, dtype=np.float32)
        ids[: len(self.dropped_slots)] = self.action_set[np.asarray(self.dropped_slots, dtype=np.int64) - SCENE_SLOTS]
        return np.concatenate([slots.ravel(), [np.float32(self.steps / self.max_drops)], ids])

    def _info(self) -> dict[str, Any]:
        return {"action_set": self.action_set.copy(), "drops": int(self.tower.dropped[SCENE_SLOTS:].sum()), "repeats": self.repeats}
