"""The grid world as a gymnasium env (`actgen/Gridworld-v0`) and as a vectorised env for actors."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from actgen.envs.action_sets import ActionSetSampler, FixedSet
from actgen.envs.gridworld import dynamics
from actgen.envs.gridworld.dynamics import GridDynamics
from actgen.envs.vector import SimulatedVectorEnv

OBSERVATION_SPACE = gym.spaces.Box(low=0, high=dynamics.SUBGOAL, shape=(dynamics.SIZE**2,), dtype=np.uint8)


def all_actions() -> FixedSet:
    """Every macro-action available, in id order: the choice is the action id itself."""
    return FixedSet(np.arange(dynamics.NUM_ACTIONS))


class GridworldEnv(gym.Env):
    """One lava-crossing grid. The action indexes this episode's available set (`info["action_set"]`).

    By default all 1024 macro-actions are available, so the action is the macro-action id. Pass an
    `action_sampler` to draw a new set each episode, or `options={"action_set": ids}` to `reset`.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(
        self,
        action_sampler: ActionSetSampler | None = None,
        max_steps: int = dynamics.DEFAULT_MAX_STEPS,
        render_mode: str | None = None,
    ):
        self.sampler = action_sampler or all_actions()
        self.observation_space = OBSERVATION_SPACE
        self.action_space = gym.spaces.Discrete(self.sampler.set_size)
        self.render_mode = render_mode
        self.grid = GridDynamics(1, max_steps)
        self.action_set = np.zeros(self.sampler.set_size, dtype=np.int64)
        self._one = np.ones(1, dtype=bool)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self.action_set = self.sampler.episode_set(options, self.np_random)
        self.grid.reset(self._one, self.np_random)
        return self.grid.observe()[0], self._info()

    def step(self, action):
        action_id = self.action_set[int(action)]
        reward, terminated, truncated = self.grid.act(np.array([action_id]))
        info = self._info()
        if terminated[0] or truncated[0]:
            info["score"] = float(self.grid.success[0])
        return self.grid.observe()[0], float(reward[0]), bool(terminated[0]), bool(truncated[0]), info

    def render(self):
        if self.render_mode == "rgb_array":
            return dynamics.render(self.grid.observe()[0])
        return None

    def _info(self) -> dict[str, Any]:
        return {
            "action_set": self.action_set.copy(),
            "subgoal_reached": bool(self.grid.subgoal_reached[0]),
            "success": bool(self.grid.success[0]),
        }


class GridworldVector(SimulatedVectorEnv):
    """`num_envs` grids stepped together in numpy, each with its own action set."""

    def __init__(self, num_envs: int, sampler: ActionSetSampler | None = None, max_steps: int = dynamics.DEFAULT_MAX_STEPS):
        super().__init__(num_envs, sampler or all_actions(), OBSERVATION_SPACE)
        self.grid = GridDynamics(num_envs, max_steps)

    def _reset_envs(self, mask: np.ndarray) -> None:
        self.grid.reset(mask, self.rng)

    def _advance(self, action_ids: np.ndarray, params: np.ndarray | None) -> tuple[np.ndarray, ...]:
        reward, terminated, truncated = self.grid.act(action_ids)
        return reward, terminated, truncated, self.grid.success.astype(np.float64)

    def _observe(self) -> np.ndarray:
        return self.grid.observe()

    def render(self, index: int = 0) -> np.ndarray:
        return dynamics.render(self.grid.observe()[index])
