"""Running statistics that normalise observations and rewards (as gym's VecNormalize does)."""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

CLIP = 10.0
EPSILON = 1e-8


class RunningNorm(nn.Module):
    """Mean and variance of a stream of vectors, merged batch by batch (Chan et al.), kept as
    buffers so they travel with the policy's weights and checkpoints."""

    def __init__(self, shape: tuple[int, ...]):
        super().__init__()
        self.register_buffer("mean", torch.zeros(shape, dtype=torch.float64))
        self.register_buffer("var", torch.ones(shape, dtype=torch.float64))
        self.register_buffer("count", torch.tensor(EPSILON, dtype=torch.float64))

    @torch.no_grad()
    def update(self, batch: torch.Tensor) -> None:
        """Merge the statistics of `batch` [n, *shape] into the running ones."""
        batch = batch.to(torch.float64)
        count = batch.shape[0]
        if count == 0:
            return
        batch_mean = batch.mean(dim=0)
        batch_var = batch.var(dim=0, unbiased=False)
        total = self.count + count
        delta = batch_mean - self.mean
        self.mean += delta * count / total
        self.var.copy_((self.var * self.count + batch_var * count + delta**2 * self.count * count / total) / total)
        self.count.copy_(total)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        normalised = (x.to(torch.float64) - self.mean) / torch.sqrt(self.var + EPSILON)
        return normalised.clamp(-CLIP, CLIP).to(torch.float32)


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
