"""Running statistics of observations (the observation half of gym's VecNormalize), kept with the policy."""

from __future__ import annotations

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
