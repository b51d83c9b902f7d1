"""A `VectorEnv` over gymnasium envs that follow actgen's env contract (CONTRIBUTING.md).

For environments that simulate one episode at a time (CREATE's pymunk, stacking's MuJoCo): the
envs are stepped one after another in this process; an actor gets parallelism by running more
actor processes, which beats subprocess vector envs on a machine with few cores.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

from actgen.envs.spec import ActionHead
from actgen.envs.vector import EpisodeSummary, VectorEnv, VectorStep

ActionConverter = Callable[[int, np.ndarray | None], Any]
"""Turns one env's (choice, continuous parameters) into that env's gymnasium action."""


class GymListVectorEnv(VectorEnv):
    def __init__(self, envs: list[gym.Env], to_gym_action: ActionConverter, head: ActionHead = ActionHead()):
        if not envs:
            raise ValueError("need at least one env")
        self.envs = envs
        self.to_gym_action = to_gym_action
        self.num_envs = len(envs)
        self.observation_space = envs[0].observation_space
        self.head = head
        self.set_size = 0
        self.action_sets = np.zeros((self.num_envs, 0), dtype=np.int64)
        self.returns = np.zeros(self.num_envs, dtype=np.float64)
        self.lengths = np.zeros(self.num_envs, dtype=np.int64)

    def reset(self, seed: int | None = None) -> np.ndarray:
        seeds = np.random.SeedSequence(seed).generate_state(self.num_envs)
        observations = []
        for i, env in enumerate(self.envs):
            obs, info = env.reset(seed=int(seeds[i]))
            observations.append(obs)
            self._set_action_set(i, info["action_set"])
        self.returns[:] = 0.0
        self.lengths[:] = 0
        return np.stack(observations)

    def step(self, choice: np.ndarray, params: np.ndarray | None = None) -> VectorStep:
        observations, finals, rewards, terminated, truncated, episodes = [], [], [], [], [], []
        for i, env in enumerate(self.envs):
            obs, reward, term, trunc, info = env.step(self.to_gym_action(int(choice[i]), None if params is None else params[i]))
            self.returns[i] += reward
            self.lengths[i] += 1
            finals.append(obs)
            if term or trunc:
                episodes.append(EpisodeSummary(i, float(self.returns[i]), float(info["score"]), int(self.lengths[i]), self.action_sets[i].copy()))
                self.returns[i] = 0.0
                self.lengths[i] = 0
                obs, info = env.reset()
            self._set_action_set(i, info["action_set"])
            observations.append(obs)
            rewards.append(reward)
            terminated.append(term)
            truncated.append(trunc and not term)
        return VectorStep(
            obs=np.stack(observations),
            reward=np.asarray(rewards, dtype=np.float32),
            terminated=np.asarray(terminated, dtype=bool),
            truncated=np.asarray(truncated, dtype=bool),
            final_obs=np.stack(finals),
            episodes=episodes,
        )

    def render(self, index: int) -> np.ndarray | None:
        return self.envs[index].render()

    def close(self) -> None:
        for env in self.envs:
            env.close()

    def _set_action_set(self, i: int, action_set: np.ndarray) -> None:
        if self.set_size == 0:
            self.set_size = len(action_set)
            self.action_sets = np.zeros((self.num_envs, self.set_size), dtype=np.int64)
        self.action_sets[i] = action_set
