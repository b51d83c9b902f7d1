"""How an embedder reads the samples of an action dataset, and how it scores reconstructions.

A codec turns raw samples (as stored by `actgen.datasets`) into network inputs, scores a
decoder's predictions of the steps after the first with a log-likelihood, and turns a prediction
back into the next decoder input (the decoder is autoregressive on its own predictions).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

LOGVAR_RANGE = (-4.0, 3.0)
"""Clamp of learned Gaussian log-variances (reference §1.3)."""


class SampleCodec(nn.Module, ABC):
    features: int
    """Width of one step of a trajectory, as the networks see it."""

    @abstractmethod
    def inputs(self, raw: torch.Tensor) -> torch.Tensor:
        """Raw trajectories [..., T, *step] to float inputs [..., T, features]."""

    @abstractmethod
    def log_likelihood(self, prediction: torch.Tensor, raw: torch.Tensor) -> torch.Tensor:
        """log p(steps 1..T-1 | prediction [..., T-1, features]), summed over steps: shape [...]."""

    @abstractmethod
    def feedback(self, prediction: torch.Tensor) -> torch.Tensor:
        """The next decoder input made from one step's prediction [..., features]."""


class OneHotCoordinates(SampleCodec):
    """Integer coordinates, each one-hot over `classes` values; reconstructed by cross-entropy."""

    def __init__(self, coordinates: int, classes: int):
        super().__init__()
        self.coordinates = coordinates
        self.classes = classes
        self.features = coordinates * classes

    def inputs(self, raw: torch.Tensor) -> torch.Tensor:
        return F.one_hot(raw.long(), self.classes).flatten(-2).float()

    def log_likelihood(self, prediction: torch.Tensor, raw: torch.Tensor) -> torch.Tensor:
        logits = prediction.unflatten(-1, (self.coordinates, self.classes))
        log_probabilities = torch.log_softmax(logits, dim=-1)
        targets = raw[..., 1:, :].long().unsqueeze(-1)
        return log_probabilities.gather(-1, targets).sum(dim=(-3, -2, -1))

    def feedback(self, prediction: torch.Tensor) -> torch.Tensor:
        logits = prediction.unflatten(-1, (self.coordinates, self.classes))
        return torch.softmax(logits, dim=-1).flatten(-2)


class GaussianFeatures(SampleCodec):
    """Real-valued features, standardised by a fixed offset and scale for the networks, and
    reconstructed under a diagonal Gaussian in the data's own units with one learned
    log-variance per feature (clamped, so the data's units set the finest resolution)."""

    def __init__(self, offset: np.ndarray, scale: np.ndarray):
        super().__init__()
        self.features = len(offset)
        self.register_buffer("offset", torch.tensor(offset, dtype=torch.float32))
        self.register_buffer("scale", torch.tensor(scale, dtype=torch.float32))
        self.logvar = nn.Parameter(torch.zeros(self.features))

    def view(self, raw: torch.Tensor) -> torch.Tensor:
        """The trajectories [..., T, features] as this codec reads them, in the data's units."""
        return raw.float()

    def inputs(self, raw: torch.Tensor) -> torch.Tensor:
        return (self.view(raw) - self.offset) / self.scale

    def log_likelihood(self, prediction: torch.Tensor, raw: torch.Tensor) -> torch.Tensor:
        error = self.view(raw)[..., 1:, :] - (prediction * self.scale + self.offset)
        logvar = self.logvar.clamp(*LOGVAR_RANGE)
        log_density = -0.5 * (error**2 * torch.exp(-logvar) + logvar + math.log(2 * math.pi))
        return log_density.sum(dim=(-2, -1))

    def feedback(self, prediction: torch.Tensor) -> torch.Tensor:
        return prediction


class GaussianDisplacements(GaussianFeatures):
    """Trajectories as displacements from their first step, under the same Gaussian.

    Where a trajectory starts says nothing about the action, and in absolute coordinates it
    drowns what the action does: on an 80-cell grid scaled to [-1, 1] one move is 0.025 of the
    input, while displacements scaled by their largest possible size keep it a step of order one.
    """

    def __init__(self, scale: np.ndarray):
        super().__init__(offset=np.zeros_like(scale), scale=scale)

    def view(self, raw: torch.Tensor) -> torch.Tensor:
        return displacements(raw)


class GaussianMoves(GaussianFeatures):
    """Trajectories as the change of each step from the one before (zero for the first), under
    the same Gaussian.

    A displacement from the start sums every move made so far, so the order of the moves is
    spread over all the later steps; the change of one step is what that step's move did (a
    move into a wall changes nothing), and each step says one thing.
    """

    def __init__(self, scale: np.ndarray):
        super().__init__(offset=np.zeros_like(scale), scale=scale)

    def view(self, raw: torch.Tensor) -> torch.Tensor:
        return step_changes(raw)


def displacements(raw: torch.Tensor) -> torch.Tensor:
    """Trajectories [..., T, features] less their first step."""
    positions = raw.float()
    return positions - positions[..., :1, :]


def step_changes(raw: torch.Tensor) -> torch.Tensor:
    """Trajectories [..., T, features] as the change of each step from the one before, the first zero."""
    positions = raw.float()
    return torch.cat([torch.zeros_like(positions[..., :1, :]), positions.diff(dim=-2)], dim=-2)
