"""Rewards scaled by the running spread of the return (the reward half of gym's VecNormalize)."""

from __future__ import annotations

import numpy as np
import torch

from actgen.policy.normalize import CLIP, EPSILON, RunningNorm


class ReturnScaler:
    """Scales rewards by the running standard deviation of the discounted return, per env stream
    (the reward half of VecNormalize); used by the learner only, never at evaluation."""

    def __init__(self, gamma: float):
        self.gamma = gamma
        self.returns: dict[tuple[str, int], float] = {}
        self.norm = RunningNorm(())

    def scale(self, stream: str, reward: np.ndarray, done: np.ndarray) -> np.ndarray:
        """Scaled rewards [T, N] of one actor's rollout (`done`: an episode ended after the step)."""
        steps, envs = reward.shape
        running = np.array([self.returns.get((stream, i), 0.0) for i in range(envs)])
        seen = np.empty_like(reward, dtype=np.float64)
        for t in range(steps):
            running = running * self.gamma + reward[t]
            seen[t] = running
            running = np.where(done[t], 0.0, running)
        for i in range(envs):
            self.returns[(stream, i)] = float(running[i])
        self.norm.update(torch.from_numpy(seen.reshape(-1)))
        std = float(torch.sqrt(self.norm.var + EPSILON))
        return np.clip(reward / std, -CLIP, CLIP).astype(np.float32)

    def state_dict(self) -> dict:
        return {"norm": self.norm.state_dict(), "streams": [[stream, index, value] for (stream, index), value in self.returns.items()]}

    def load_state_dict(self, state: dict) -> None:
        self.norm.load_state_dict(state["norm"])
        self.returns = {(stream, int(index)): float(value) for stream, index, value in state["streams"]}
