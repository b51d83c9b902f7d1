"""How an embedder reads the samples of an action dataset, and how it scores reconstructions.

A codec turns raw samples (as stored by `actgen.datasets`) into network inputs, scores a
decoder's predictions of the steps after the first with a log-likelihood, and turns a prediction
back into the next decoder input (the decoder is autoregressive on its own predictions). A codec
of one-step samples (a picture) is not autoregressive: its decoder predicts the whole sample.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from actgen.embedding.networks import FrameDecoder, FrameEncoder

LOGVAR_RANGE = (-4.0, 3.0)
"""Clamp of learned Gaussian log-variances (reference §1.3)."""
PIXEL_EPS = 1e-3
"""Pixel means are kept this far inside (0, 1) before their logit, and variances above it."""


class SampleCodec(nn.Module, ABC):
    features: int
    """Width of one step of a trajectory, as the networks see it."""
    autoregressive = True
    """Whether the decoder starts from a sample's real first step and predicts the steps after it;
    otherwise it predicts the sample's one step from the latents alone."""

    @abstractmethod
    def inputs(self, raw: torch.Tensor) -> torch.Tensor:
        """Raw trajectories [..., T, *step] to float inputs [..., T, features]."""

    @abstractmethod
    def log_likelihood(self, prediction: torch.Tensor, raw: torch.Tensor) -> torch.Tensor:
        """log p(steps 1..T-1 | prediction [..., T-1, features]), summed over steps: shape [...]
        (of the one step, prediction [..., 1, features], when not `autoregressive`)."""

    def feedback(self, prediction: torch.Tensor) -> torch.Tensor:
        """The next decoder input made from one step's prediction [..., features]."""
        return prediction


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
        log_density = gaussian_log_density(self.view(raw)[..., 1:, :], prediction * self.scale + self.offset, self.logvar)
        return log_density.sum(dim=(-2, -1))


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


def gaussian_log_density(x: torch.Tensor, mean: torch.Tensor, logvar: torch.Tensor) -> torch.Tensor:
    """Elementwise log N(x; mean, exp(logvar)), the log-variance clamped to LOGVAR_RANGE."""
    logvar = logvar.clamp(*LOGVAR_RANGE)
    return -0.5 * ((x - mean) ** 2 * torch.exp(-logvar) + logvar + math.log(2 * math.pi))


def pixels(raw: torch.Tensor) -> torch.Tensor:
    """uint8 images to floats in [-0.5, 0.5] (reference: image / 255 - 0.5)."""
    return raw.float() / 255.0 - 0.5


def composite_over(image: torch.Tensor, mask: torch.Tensor, background: torch.Tensor) -> torch.Tensor:
    """mask * image + (1 - mask) * background: where the mask is 0 the background shows through."""
    return mask * image + (1.0 - mask) * background


@dataclass(frozen=True)
class FrameStatistics:
    """Per-pixel mean and variance of frames [C, H, W], in [-0.5, 0.5] units (see `frame_statistics`)."""

    mean: np.ndarray
    variance: np.ndarray


def frame_statistics(batches: Iterable[np.ndarray]) -> FrameStatistics:
    """The per-pixel mean and variance over every frame of `batches` of uint8 frames [..., C, H, W]."""
    total = squares = None
    count = 0
    for batch in batches:
        frames = pixels(torch.from_numpy(np.array(batch))).double().flatten(0, -4)
        total = frames.sum(dim=0) if total is None else total + frames.sum(dim=0)
        squares = (frames**2).sum(dim=0) if squares is None else squares + (frames**2).sum(dim=0)
        count += len(frames)
    mean = total / count
    return FrameStatistics(mean.float().numpy(), (squares / count - mean**2).clamp(min=0).float().numpy())


class PixelCodec(SampleCodec):
    """Frames of `channels` x `size` x `size` uint8 pixels, read by a `FrameEncoder` into flat
    features and drawn back by a `FrameDecoder`; a drawn frame is scored under a Gaussian per pixel
    with one learned log-variance per pixel (reference §1.2), in [-0.5, 0.5] units, so the clamp
    of the log-variance sets a finest resolution of exp(-2) = 0.14 of the pixel range.

    Given the training frames' statistics, the decoder starts out drawing their mean frame (a
    learned per-pixel logit offset) under their per-pixel variance: what a decoder that ignores
    its latents does best. From a blank start (every pixel 0, variance 1) a few hundred steps of
    the optimiser, which move each parameter by about the learning rate, leave the pixels' values
    and variances far from the data's, and the latents unused.
    """

    def __init__(self, channels: int, size: int, decoded_channels: int, statistics: FrameStatistics | None = None):
        super().__init__()
        self.channels = channels
        self.encoder = FrameEncoder(channels, size)
        self.decoder = FrameDecoder(decoded_channels, size)
        self.features = self.encoder.features
        offset = torch.zeros(decoded_channels, size, size)
        logvar = torch.zeros(channels, size, size)
        if statistics is not None:
            offset[:channels] = torch.logit(torch.from_numpy(statistics.mean) + 0.5, eps=PIXEL_EPS)
            logvar = torch.log(torch.from_numpy(statistics.variance).clamp(min=PIXEL_EPS)).clamp(*LOGVAR_RANGE)
        self.logit_offset = nn.Parameter(offset)
        self.logvar = nn.Parameter(logvar)
        self.to(memory_format=torch.channels_last)  # the CPU convolutions run about 1.2x faster

    def encode(self, raw: torch.Tensor) -> torch.Tensor:
        """Frames [..., C, H, W] to features [..., features], all frames in one batch."""
        return self.encoder(pixels(raw).flatten(0, -4)).unflatten(0, raw.shape[:-3])

    def decode(self, prediction: torch.Tensor) -> torch.Tensor:
        """Features [..., features] to decoder outputs in (0, 1), [..., decoded channels, H, W]."""
        logits = self.decoder(prediction.flatten(0, -2)) + self.logit_offset
        return torch.sigmoid(logits).unflatten(0, prediction.shape[:-1])

    def pixel_log_likelihood(self, frames: torch.Tensor, raw_targets: torch.Tensor) -> torch.Tensor:
        """log p(raw_targets [..., F frames, C, H, W] | predicted frames in [-0.5, 0.5]), summed over the frames: [...]."""
        return gaussian_log_density(pixels(raw_targets), frames, self.logvar).sum(dim=(-4, -3, -2, -1))


class PictureCodec(PixelCodec):
    """One picture per sample, uint8 [C, H, W] (stacking): a one-step sample, which the decoder
    predicts whole from the latents."""

    autoregressive = False

    def __init__(self, channels: int, size: int, statistics: FrameStatistics | None = None):
        super().__init__(channels, size, decoded_channels=channels, statistics=statistics)

    def inputs(self, raw: torch.Tensor) -> torch.Tensor:
        return self.encode(raw).unsqueeze(-2)

    def log_likelihood(self, prediction: torch.Tensor, raw: torch.Tensor) -> torch.Tensor:
        return self.pixel_log_likelihood(self.decode(prediction) - 0.5, raw.unsqueeze(-4))


class MaskedVideoCodec(PixelCodec):
    """Videos, uint8 [T, C, H, W] per sample (CREATE): each frame is encoded alone; each predicted
    step is drawn as an image and a mask, and the predicted frame is the image where the mask is
    1 and the sample's first real frame where it is 0 (reference `--image-mask`), so the decoder
    draws only what moved."""

    def __init__(self, channels: int, size: int, statistics: FrameStatistics | None = None):
        super().__init__(channels, size, decoded_channels=channels + 1, statistics=statistics)

    def inputs(self, raw: torch.Tensor) -> torch.Tensor:
        return self.encode(raw)

    def predicted_frames(self, prediction: torch.Tensor, raw: torch.Tensor) -> torch.Tensor:
        """Frames [..., T-1, C, H, W] in [-0.5, 0.5] from step predictions [..., T-1, features]."""
        decoded = self.decode(prediction)
        image, mask = decoded[..., : self.channels, :, :] - 0.5, decoded[..., self.channels :, :, :]
        return composite_over(image, mask, pixels(raw[..., :1, :, :, :]))

    def log_likelihood(self, prediction: torch.Tensor, raw: torch.Tensor) -> torch.Tensor:
        return self.pixel_log_likelihood(self.predicted_frames(prediction, raw), raw[..., 1:, :, :, :])
