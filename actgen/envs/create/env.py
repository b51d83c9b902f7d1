"""CREATE as gymnasium envs: `actgen/CreatePush-v0`, `CreateNavigate-v0`, `CreateObstacle-v0`, `CreateSeesaw-v0`.

An action is `{"index": i, "position": (x, y)}`: tool `info["action_set"][i]` placed at (x, y) in
[-1, 1]². Each episode's set is drawn from the env's `action_sampler`; the env then puts the no-op
tool in slot 0 (moving it there if the sampler drew it, otherwise in place of the sampler's first
draw, as the original overwrote slot 0), so every set has the no-op first and `set_size` distinct
tools in all.

Observations are either the last `frame_stack` grayscale frames, uint8 [frames, 84, 84] (one
frame per agent step, zeros before the first), or a float32 state vector (`state_vector`) that
names each placed tool by its id, never by its parameters: the policy describes it by the same
embedding it chooses tools by (`EnvSpec.observed_actions`).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from actgen.envs.action_sets import ActionSetSampler, UniformSets
from actgen.envs.create.catalog import NO_OP_ID, tool
from actgen.envs.create.game import CreateGame
from actgen.envs.create.levels import Level, load_level, mover_count
from actgen.envs.create.render import render
from actgen.envs.create.world import (
    HALF_SIZE,
    SUBSTEPS_PER_ACTION,
    TIME_STEP,
    WORLD_SIZE,
    to_normalized,
)
from actgen.splits import reference_splits

FRAME_SIZE = int(WORLD_SIZE)
DEFAULT_SET_SIZE = 50
"""Tools per episode, no-op included (the paper's 50)."""
DEFAULT_FRAME_STACK = 3
DEFAULT_STATE_TOOL_SLOTS = 8
PLACEMENT_FEATURES = 3
"""Per placed-tool slot: 1 if used, x, y (the tool's id is in the vector's last part)."""
NO_TOOL = -1.0
"""The id of an unused placed-tool slot."""
MOVER_FEATURES = 7
"""Per moving object: x, y, vx, vy, cos and sin of its angle, its spin."""
SUBGOAL_FEATURES = 3
"""Per sub-goal: x, y, 1 while unreached."""
EPISODE_FEATURES = 2 + 3
"""The goal's x, y; target hit, goal hit and the fraction of the episode's steps used."""


def default_sampler(set_size: int = DEFAULT_SET_SIZE) -> ActionSetSampler:
    """Sets of the reference `gran1` training tools (the paper's default CREATE split)."""
    pool = reference_splits("create_gran1").train
    return UniformSets(pool[pool != NO_OP_ID], set_size)


def no_op_first(action_set: np.ndarray) -> np.ndarray:
    """The set with the no-op in slot 0: moved there if present, else in place of the first tool."""
    action_set = np.array(action_set, dtype=np.int64)
    where = np.flatnonzero(action_set == NO_OP_ID)
    if len(where):
        action_set[[0, where[0]]] = action_set[[where[0], 0]]
    else:
        action_set[0] = NO_OP_ID
    return action_set


def gym_action(choice: int, params: np.ndarray | None) -> dict[str, Any]:
    """The env's action from a vector env's (choice, placement parameters)."""
    return {"index": int(choice), "position": np.asarray(params, dtype=np.float32)}


class CreateEnv(gym.Env):
    """One CREATE level. See the module docstring for actions and observations."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 1.0 / (SUBSTEPS_PER_ACTION * TIME_STEP)}
    """One frame per agent step: played at this rate, a video runs in simulated time."""

    def __init__(
        self,
        level: str | Level = "push",
        action_sampler: ActionSetSampler | None = None,
        observation: str = "image",
        frame_stack: int = DEFAULT_FRAME_STACK,
        state_tool_slots: int = DEFAULT_STATE_TOOL_SLOTS,
        render_mode: str | None = None,
    ):
        if observation not in ("image", "state"):
            raise ValueError(f"observation must be 'image' or 'state', not {observation!r}")
        self.level = load_level(level) if isinstance(level, str) else level
        self.sampler = action_sampler or default_sampler()
        self.game = CreateGame(self.level)
        self.observation = observation
        self.frame_stack = frame_stack
        self.state_tool_slots = state_tool_slots
        self.render_mode = render_mode
        self.action_space = gym.spaces.Dict(
            {"index": gym.spaces.Discrete(self.sampler.set_size), "position": gym.spaces.Box(-1.0, 1.0, (2,), np.float32)}
        )
        self.observation_space = observation_space(self.level, observation, frame_stack, state_tool_slots)
        self.action_set = np.zeros(self.sampler.set_size, dtype=np.int64)
        self.frames = np.zeros((frame_stack, FRAME_SIZE, FRAME_SIZE), dtype=np.uint8)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        options = options or {}
        if "action_set" in options:
            action_set = np.asarray(options["action_set"], dtype=np.int64).copy()
            if action_set.shape != (self.sampler.set_size,) or action_set[0] != NO_OP_ID:
                raise ValueError(f"action_set must hold {self.sampler.set_size} tool ids, the no-op ({NO_OP_ID}) first")
            self.action_set = action_set
        else:
            self.action_set = no_op_first(self.sampler.sample(self.np_random))
        self.game.reset(self.np_random)
        self.frames[:] = 0
        return self._observe(), self._info()

    def step(self, action: dict[str, Any]):
        tool_id = self.action_set[int(action["index"])]
        result = self.game.act(tool(tool_id), np.asarray(action["position"], dtype=np.float32))
        info = self._info()
        info.update(placed=result.placed, blocked=result.blocked)
        if result.terminated or result.truncated:
            info["score"] = float(self.game.goal_hit)
        return self._observe(), float(result.reward), result.terminated, result.truncated, info

    def render(self) -> np.ndarray | None:
        if self.render_mode == "rgb_array":
            return render(self.game.scene.world)
        return None

    def _observe(self) -> np.ndarray:
        if self.observation == "state":
            return state_vector(self.game, self.state_tool_slots)
        self.frames[:-1] = self.frames[1:]
        self.frames[-1] = render(self.game.scene.world, FRAME_SIZE, gray=True)
        return self.frames.copy()

    def _info(self) -> dict[str, Any]:
        return {
            "action_set": self.action_set.copy(),
            "target_hit": bool(self.game.target_hit),
            "goal_hit": bool(self.game.goal_hit),
        }


class CreatePushEnv(CreateEnv):
    def __init__(self, **kwargs):
        super().__init__(level="push", **kwargs)


class CreateNavigateEnv(CreateEnv):
    def __init__(self, **kwargs):
        super().__init__(level="navigate", **kwargs)


class CreateObstacleEnv(CreateEnv):
    def __init__(self, **kwargs):
        super().__init__(level="obstacle", **kwargs)


class CreateSeesawEnv(CreateEnv):
    def __init__(self, **kwargs):
        super().__init__(level="seesaw", **kwargs)


def observation_space(level: Level, observation: str, frame_stack: int, state_tool_slots: int) -> gym.spaces.Box:
    """The observation space of a `CreateEnv` of `level` with these settings."""
    if observation == "image":
        return gym.spaces.Box(0, 255, (frame_stack, FRAME_SIZE, FRAME_SIZE), np.uint8)
    return gym.spaces.Box(-np.inf, np.inf, (state_size(level, state_tool_slots),), np.float32)


def state_size(level: Level, tool_slots: int) -> int:
    """The length of `state_vector` in `level`."""
    subgoals = len(level.target_subgoals) + len(level.marker_subgoals)
    return MOVER_FEATURES * mover_count(level) + SUBGOAL_FEATURES * subgoals + EPISODE_FEATURES + tool_slots * (PLACEMENT_FEATURES + 1)


def state_vector(game: CreateGame, tool_slots: int) -> np.ndarray:
    """The compact observation, float32, in this order:

    - per moving object (the target, the marker, then the level's balls and crates): x, y, vx, vy,
      cos and sin of its angle, its spin (rad/s);
    - the goal's x, y; per sub-goal (the target's, then the marker's): x, y, 1 while unreached;
    - target hit, goal hit (0 or 1), and the fraction of the episode's steps used;
    - `tool_slots` slots of PLACEMENT_FEATURES for the last tools placed, oldest first: 1, x, y;
      unused slots are zeros;
    - last, the ids of those tools (whole numbers as floats), in the same order, NO_TOOL for an
      unused slot. What a tool does is not here: a policy reads it from the tool's embedding.

    Positions are in [-1, 1] units, velocities in those units per second.
    """
    scene, parts = game.scene, []
    for thing in scene.movers:
        body = thing.body
        parts += [*to_normalized(body.position), body.velocity.x / HALF_SIZE, body.velocity.y / HALF_SIZE]
        parts += [np.cos(body.angle), np.sin(body.angle), body.angular_velocity]
    parts += to_normalized(scene.goal.position)
    for subgoal in (*scene.target_subgoals, *scene.marker_subgoals):
        parts += [*to_normalized(subgoal.position), float(subgoal not in game.reached)]
    parts += [float(game.target_hit), float(game.goal_hit), game.steps / game.level.max_steps]
    slots = np.zeros((tool_slots, PLACEMENT_FEATURES), dtype=np.float32)
    ids = np.full(tool_slots, NO_TOOL, dtype=np.float32)
    for i, placement in enumerate(game.placements[-tool_slots:] if tool_slots else []):
        slots[i] = (1.0, *placement.position)
        ids[i] = placement.tool.id
    return np.concatenate([np.asarray(parts, dtype=np.float32), slots.ravel(), ids])

