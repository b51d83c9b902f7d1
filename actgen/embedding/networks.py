"""Building blocks of the embedders."""

from __future__ import annotations

import torch
from torch import nn


def relu_linear(in_features: int, out_features: int) -> nn.Linear:
    """A linear layer initialised for a ReLU network (Xavier normal, ReLU gain, zero bias)."""
    layer = nn.Linear(in_features, out_features)
    nn.init.xavier_normal_(layer.weight, gain=nn.init.calculate_gain("relu"))
    nn.init.zeros_(layer.bias)
    return layer


class ResidualMLP(nn.Module):
    """`depth` linear layers of one width with ReLUs between them, then ReLU(output + input)."""

    def __init__(self, width: int, depth: int):
        super().__init__()
        self.layers = nn.ModuleList(relu_linear(width, width) for _ in range(depth))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = x
        for i, layer in enumerate(self.layers):
            h = layer(h)
            if i < len(self.layers) - 1:
                h = torch.relu(h)
        return torch.relu(h + x)


class TrajectoryEncoder(nn.Module):
    """A two-layer bidirectional LSTM over the steps of a trajectory, averaged over steps and directions."""

    def __init__(self, features: int, hidden: int):
        super().__init__()
        self.hidden = hidden
        self.lstm = nn.LSTM(features, hidden, num_layers=2, batch_first=True, bidirectional=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """[N, T, F] trajectories to [N, hidden] features."""
        output, _ = self.lstm(x)
        return output.view(*output.shape[:2], 2, self.hidden).mean(dim=(1, 2))


class GaussianLayer(nn.Module):
    """A diagonal Gaussian whose mean is a linear map of its input and whose log-variance is one
    learned vector shared by every input (reference §1.2: the posterior and prior of z)."""

    def __init__(self, in_features: int, dim: int):
        super().__init__()
        self.mean = nn.Linear(in_features, dim)
        self.logvar = nn.Parameter(torch.zeros(dim))

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mean = self.mean(x)
        return mean, self.logvar.expand_as(mean)


def reparameterise(mean: torch.Tensor, logvar: torch.Tensor) -> torch.Tensor:
    return mean + torch.randn_like(mean) * torch.exp(0.5 * logvar)


def gaussian_kl(mean_q: torch.Tensor, logvar_q: torch.Tensor, mean_p: torch.Tensor | None = None, logvar_p: torch.Tensor | None = None) -> torch.Tensor:
    """KL(q || p) of diagonal Gaussians, summed over the last axis (p: standard normal if omitted)."""
    if mean_p is None:
        mean_p = torch.zeros_like(mean_q)
        logvar_p = torch.zeros_like(logvar_q)
    variance_ratio = torch.exp(logvar_q - logvar_p)
    mean_term = (mean_q - mean_p) ** 2 * torch.exp(-logvar_p)
    return 0.5 * (variance_ratio + mean_term - 1.0 - (logvar_q - logvar_p)).sum(dim=-1)

