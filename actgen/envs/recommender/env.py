"""The recommender as a gymnasium env (`actgen/Recommender-v0`) and as a vectorised env for actors."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from actgen.envs.action_sets import ActionSetSampler, FixedSet
from actgen.envs.recommender import dynamics
from actgen.envs.recommender.dynamics import UserDynamics
from actgen.envs.vector import SimulatedVectorEnv

OBSERVATION_SPACE = gym.spaces.Box(low=-1.0, high=1.0, shape=(dynamics.LATENT_DIM,), dtype=np.float32)


def all_products() -> FixedSet:
    """Every product available, in id order: the choice is the product id itself."""
    return FixedSet(np.arange(dynamics.NUM_PRODUCTS))


class RecommenderEnv(gym.Env):
    """One user at a time. The action indexes this episode's available products (`info["action_set"]`).

    The observation is the user's interests ω / ‖ω‖, the reward 1 for a click, and the episode ends
    when the user leaves (terminated) or after `max_steps` recommendations (truncated). By default
    all 10,000 products are available, so the action is the product id. Pass an `action_sampler`
    to draw a new set each episode, or `options={"action_set": ids}` to `reset`.
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        action_sampler: ActionSetSampler | None = None,
        max_steps: int = dynamics.DEFAULT_MAX_STEPS,
        catalogue_seed: int = dynamics.DEFAULT_CATALOGUE_SEED,
    ):
        self.sampler = action_sampler or all_products()
        self.observation_space = OBSERVATION_SPACE
        self.action_space = gym.spaces.Discrete(self.sampler.set_size)
        self.users = UserDynamics(1, max_steps, catalogue_seed)
        self.action_set = np.zeros(self.sampler.set_size, dtype=np.int64)
        self._one = np.ones(1, dtype=bool)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self.action_set = self.sampler.episode_set(options, self.np_random)
        self.users.reset(self._one, self.np_random)
        return self.users.observe()[0], {"action_set": self.action_set.copy()}

    def step(self, action):
        product = self.action_set[int(action) : int(action) + 1]
        click, terminated, truncated, ctr = self.users.recommend(product, self.np_random)
        info: dict[str, Any] = {"action_set": self.action_set.copy(), "click_probability": float(ctr[0])}
        if terminated[0] or truncated[0]:
            info["score"] = float(self.users.scores()[0])
        return self.users.observe()[0], float(click[0]), bool(terminated[0]), bool(truncated[0]), info


class RecommenderVector(SimulatedVectorEnv):
    """`num_envs` users served together in numpy, each with their own available products."""

    def __init__(
        self,
        num_envs: int,
        sampler: ActionSetSampler | None = None,
        max_steps: int = dynamics.DEFAULT_MAX_STEPS,
        catalogue_seed: int = dynamics.DEFAULT_CATALOGUE_SEED,
    ):
        super().__init__(num_envs, sampler or all_products(), OBSERVATION_SPACE)
        self.users = UserDynamics(num_envs, max_steps, catalogue_seed)

    def _reset_envs(self, mask: np.ndarray) -> None:
        self.users.reset(mask, self.rng)

    def _advance(self, action_ids: np.ndarray, params: np.ndarray | None) -> tuple[np.ndarray, ...]:
        click, terminated, truncated, _ = self.users.recommend(action_ids, self.rng)
        return click.astype(np.float64), terminated, truncated, self.users.scores()

    def _observe(self) -> np.ndarray:
        return self.users.observe()
