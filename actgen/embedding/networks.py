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


class FlatTrajectoryEncoder(nn.Module):
    """An MLP over a whole fixed-length trajectory, its steps side by side: the order of the steps
    and the differences between them are linear functions of its input, and it costs a small
    fraction of the LSTM's pass on a CPU (`embedding.encoder = "mlp"`, beyond the reference)."""

    def __init__(self, features: int, steps: int, hidden: int):
        super().__init__()
        self.steps = steps
        self.net = nn.Sequential(relu_linear(steps * features, hidden), nn.ReLU(), ResidualMLP(hidden, 2))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """[N, T, F] trajectories, T the encoder's steps, to [N, hidden] features."""
        if x.shape[-2] != self.steps:
            raise ValueError(f"the flat trajectory encoder reads {self.steps} steps, got {x.shape[-2]}")
        return self.net(x.flatten(-2))


def make_encoder(kind: str, features: int, hidden: int, steps: int | None) -> nn.Module:
    """The trajectory encoder `kind` names (`embedding.encoder`): "lstm" or "mlp" (which needs `steps`)."""
    if kind == "lstm":
        return TrajectoryEncoder(features, hidden)
    if kind == "mlp":
        if steps is None:
            raise ValueError("the flat trajectory encoder needs the trajectories' length")
        return FlatTrajectoryEncoder(features, steps, hidden)
    raise ValueError(f"unknown trajectory encoder {kind!r}")


class GlobalBatchNorm(nn.Module):
    """A batch norm of every element of its input as one channel: one mean, one variance and one
    affine pair for the whole tensor (the reference's `BatchNorm1d(1)` after its latents' layers).
    It fixes the overall scale of a latent's outputs; offsets between dimensions satisfy it as
    well as differences between inputs do, so it does not by itself keep a latent from saying the
    same for every input."""

    def __init__(self):
        super().__init__()
        self.norm = nn.BatchNorm1d(1, eps=1e-3, momentum=1e-2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.norm(x.reshape(-1, 1)).view_as(x)


class GaussianLayer(nn.Module):
    """A diagonal Gaussian whose mean is a linear map of its input (then, optionally, a
    `GlobalBatchNorm`) and whose log-variance is one learned vector shared by every input
    (reference §1.2: the posterior and prior of z)."""

    def __init__(self, in_features: int, dim: int, batch_norm: bool = False):
        super().__init__()
        self.mean = nn.Linear(in_features, dim)
        self.norm = GlobalBatchNorm() if batch_norm else nn.Identity()
        self.logvar = nn.Parameter(torch.zeros(dim))

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mean = self.norm(self.mean(x))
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



FRAME_CHANNELS = (8, 16, 16, 32, 32, 32)
"""Channels after each halving of a frame (reference §1.2: 8, 16, 16, 32 at 48 x 48 and
8, 16, 16, 32, 32 at 84 x 84); frames needing more halvings keep the last width."""
SMALLEST_MAP = 3
"""A frame is halved until its feature map is at most this many pixels wide (48 and 84 -> 3)."""


def halvings(size: int) -> list[int]:
    """The widths of a square frame's feature maps, from `size` down to at most SMALLEST_MAP."""
    sizes = [size]
    while sizes[-1] > SMALLEST_MAP:
        sizes.append(-(-sizes[-1] // 2))
    return sizes


def _frame_channels(stage: int) -> int:
    return FRAME_CHANNELS[min(stage, len(FRAME_CHANNELS) - 1)]


def _conv_bn_relu(conv: nn.Module, channels: int) -> list[nn.Module]:
    return [conv, nn.BatchNorm2d(channels), nn.ReLU()]


class FrameEncoder(nn.Module):
    """A small CNN from frames [N, C, size, size] to flat features [N, features] (reference
    §1.2): per halving a 3x3 stride-2 conv, then a 3x3 conv (but after the last halving), each
    with batch norm and ReLU."""

    def __init__(self, channels: int, size: int):
        super().__init__()
        sizes = halvings(size)
        if len(sizes) < 2:
            raise ValueError(f"frames of {size} pixels are too small for the frame encoder")
        layers: list[nn.Module] = []
        previous = channels
        for stage in range(len(sizes) - 1):
            width = _frame_channels(stage)
            layers += _conv_bn_relu(nn.Conv2d(previous, width, 3, stride=2, padding=1), width)
            if stage < len(sizes) - 2:
                layers += _conv_bn_relu(nn.Conv2d(width, width, 3, padding=1), width)
            previous = width
        self.layers = nn.Sequential(*layers)
        self.map_shape = (previous, sizes[-1], sizes[-1])
        self.features = previous * sizes[-1] ** 2

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        return self.layers(frames).flatten(1)


class FrameDecoder(nn.Module):
    """The mirror of a `FrameEncoder`: flat features [N, features] to per-pixel logits [N,
    channels, size, size]. Per halving, from the smallest map up: a 3x3 conv, then a 3x3 stride-2
    transposed conv to the larger width, each with batch norm and ReLU, except that the last
    transposed conv gives the logits (on CPU the layers at the full width cost the most; this
    keeps one there)."""

    def __init__(self, channels: int, size: int):
        super().__init__()
        sizes = halvings(size)
        layers: list[nn.Module] = []
        for stage in reversed(range(len(sizes) - 1)):
            width = _frame_channels(stage)
            small, large = sizes[stage + 1], sizes[stage]
            layers += _conv_bn_relu(nn.Conv2d(width, width, 3, padding=1), width)
            wider = _frame_channels(stage - 1) if stage else channels
            upsample = nn.ConvTranspose2d(width, wider, 3, stride=2, padding=1, output_padding=large - (2 * small - 1))
            layers += _conv_bn_relu(upsample, wider) if stage else [upsample]
        self.layers = nn.Sequential(*layers)
        self.map_shape = (_frame_channels(len(sizes) - 2), sizes[-1], sizes[-1])

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        return self.layers(features.view(-1, *self.map_shape))
