"""The vectorised environment interface that actors and evaluators step.

A `VectorEnv` runs `num_envs` episodes side by side and resets each one as soon as it ends
(gymnasium's "same-step" autoreset): the observation returned for a finished env is the first
observation of its next episode, the last one is in `final_obs`, and its summary is in `episodes`.
Each env has its own available action set (`action_sets[i]`, global ids, redrawn at every reset);
a step takes, per env, an index into that set and, for parameterised actions, a vector of
continuous parameters in [-1, 1].
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from actgen.envs.action_sets import ActionSetSampler
from actgen.envs.spec import ActionHead


@dataclass(frozen=True)
class EpisodeSummary:
    """One finished episode."""

    env_index: int
    episode_return: float
    score: float
    """The environment's metric for this episode: success (0/1), click-through rate or height."""
    length: int
    action_set: np.ndarray


@dataclass(frozen=True)
class VectorStep:
    obs: np.ndarray
    reward: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    final_obs: np.ndarray
    """The observation each env reached, before any reset (equal to `obs` where no episode ended)."""
    episodes: list[EpisodeSummary]


class VectorEnv(ABC):
    """`num_envs` environments stepped together, each with its own available action set."""

    num_envs: int
    observation_space: gym.spaces.Box
    """The space of one env's observation."""
    set_size: int
    head: ActionHead = ActionHead()
    """What a step takes besides the choice: the continuous parameters, whether there is a stop choice."""
    action_sets: np.ndarray
    """int64 [num_envs, set_size]: the global ids available to each env in its current episode."""

    @abstractmethod
    def reset(self, seed: int | None = None) -> np.ndarray:
        """Start a fresh episode in every env; the observations, [num_envs, *obs_shape]."""

    @abstractmethod
    def step(self, choice: np.ndarray, params: np.ndarray | None = None) -> VectorStep:
        """`choice[i]` indexes `action_sets[i]`; `params[i]` are its continuous parameters."""

    def render(self, index: int) -> np.ndarray | None:
        """An RGB image [H, W, 3] of env `index` as it is now, or None if the env cannot draw itself."""
        return None

    def close(self) -> None:
        """Release what the envs hold (renderers, simulators)."""


class SimulatedVectorEnv(VectorEnv):
    """A base for envs whose simulation is vectorised over all envs at once (numpy arrays).

    Subclasses implement the dynamics (`_reset_envs`, `_advance`, `_observe`); this class draws
    the action sets, maps choices to global ids, accumulates returns and lengths, and resets
    finished envs.
    """

    def __init__(self, num_envs: int, sampler: ActionSetSampler, observation_space: gym.spaces.Box):
        self.num_envs = num_envs
        self.sampler = sampler
        self.set_size = sampler.set_size
        self.observation_space = observation_space
        self.rng = np.random.default_rng()
        self.action_sets = np.zeros((num_envs, self.set_size), dtype=np.int64)
        self.returns = np.zeros(num_envs, dtype=np.float64)
        self.lengths = np.zeros(num_envs, dtype=np.int64)

    @abstractmethod
    def _reset_envs(self, mask: np.ndarray) -> None:
        """Start a new episode in the envs where `mask` is true, drawing from `self.rng`."""

    @abstractmethod
    def _advance(self, action_ids: np.ndarray, params: np.ndarray | None) -> tuple[np.ndarray, ...]:
        """Apply one global action id per env: (reward, terminated, truncated, score) arrays."""

    @abstractmethod
    def _observe(self) -> np.ndarray:
        """The current observation of every env."""

    def reset(self, seed: int | None = None) -> np.ndarray:
        self.rng = np.random.default_rng(seed)
        everyone = np.ones(self.num_envs, dtype=bool)
        self._start_episodes(everyone)
        return self._observe()

    def step(self, choice: np.ndarray, params: np.ndarray | None = None) -> VectorStep:
        choice = np.asarray(choice, dtype=np.int64)
        if choice.shape != (self.num_envs,) or choice.min() < 0 or choice.max() >= self.set_size:
            raise ValueError(f"choices must be {self.num_envs} indices in [0, {self.set_size})")
        action_ids = self.action_sets[np.arange(self.num_envs), choice]
        reward, terminated, truncated, score = self._advance(action_ids, params)
        truncated = truncated & ~terminated
        self.returns += reward
        self.lengths += 1
        final_obs = self._observe()
        done = terminated | truncated
        episodes = [
            EpisodeSummary(int(i), float(self.returns[i]), float(score[i]), int(self.lengths[i]), self.action_sets[i].copy())
            for i in np.flatnonzero(done)
        ]
        obs = final_obs
        if episodes:
            self._start_episodes(done)
            obs = self._observe()
        return VectorStep(obs, reward.astype(np.float32), terminated, truncated, final_obs, episodes)

    def _start_episodes(self, mask: np.ndarray) -> None:
        for i in np.flatnonzero(mask):
            self.action_sets[i] = self.sampler.sample(self.rng)
        self.returns[mask] = 0.0
        self.lengths[mask] = 0
        self._reset_envs(mask)
