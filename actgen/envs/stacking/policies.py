"""Scripted stacking policies, the yardsticks a learned policy should beat.

`FlatFirstPolicy` knows every shape's true geometry and sees the cylinders (privileged
information no learned policy gets); `actgen.baseline.RandomPlayer` chooses uniformly, stop included.
"""

from __future__ import annotations

from functools import cache

import gymnasium as gym
import numpy as np

from actgen.baseline import Baselines, RandomPlayer
from actgen.config import RunConfig
from actgen.envs.action_sets import UniformSets
from actgen.envs.stacking.env import SCENE_SLOTS, StackingEnv
from actgen.envs.stacking.suite import make_env
from actgen.envs.stacking.shapes import NUM_SHAPES, all_shapes, unit_mesh

FLAT_TOPPED_TYPES = frozenset({"cube", "rectangle", "half_rectangle", "horizontal_rectangle", "arch", "cylinder"})
"""Types whose hull has a flat horizontal top and bottom, so that another shape can rest on them."""


@cache
def extents() -> np.ndarray:
    """Width along x (as dropped, rotation included) and height of every shape, metres: [810, 2]."""
    sizes = np.zeros((NUM_SHAPES, 2))
    for s in all_shapes():
        if s.type.primitive is None:
            vertices = unit_mesh(s.type.name).vertices * s.scale
            x = vertices[:, 0] * np.cos(s.angle) - vertices[:, 1] * np.sin(s.angle)
            sizes[s.id] = np.ptp(x), np.ptp(vertices[:, 2])
        elif s.type.primitive == "capsule":
            sizes[s.id] = 2 * s.scale, 4 * s.scale
        else:
            sizes[s.id] = 2 * s.scale, 2 * s.scale
    return sizes


class FlatFirstPolicy:
    """Drops the flat-topped shapes, flattest (height / width) first, centred between the cylinders; then stops."""

    def __init__(self, env: gym.Env):
        self.env: StackingEnv = env.unwrapped
        self.flat = np.array([s.type.name in FLAT_TOPPED_TYPES for s in all_shapes()])

    def __call__(self, obs: np.ndarray) -> dict[str, np.ndarray | int]:
        env = self.env
        used = env.tower.dropped[SCENE_SLOTS:]
        candidates = [i for i, shape_id in enumerate(env.action_set) if self.flat[shape_id] and not used[i]]
        if not candidates:
            return {"index": env.set_size, "x": np.zeros(1, dtype=np.float32)}
        width, height = extents()[env.action_set[candidates]].T
        choice = candidates[int(np.argmin(height / width))]
        middle = env.tower.centres()[:SCENE_SLOTS, 0].mean()
        return {"index": choice, "x": np.array([middle], dtype=np.float32)}


def _split_env(run: RunConfig, actions: np.ndarray) -> StackingEnv:
    return make_env(run.stacking, UniformSets(actions, run.sampling.eval_set_size))


BASELINES = Baselines(
    make_env=_split_env,
    players={"random": RandomPlayer, "heuristic": lambda env, seed: FlatFirstPolicy(env)},
)
"""`actgen baseline --env stacking --policy random|heuristic`."""
