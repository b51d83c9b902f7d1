"""The hierarchical VAE over action datasets: a Neural Statistician for trajectories (paper Eq. 1).

For one action with dataset D = {x_1 .. x_S}:
  q(c | D)       the statistic network: per-sample features, mean-pooled over D, to a Gaussian;
  q(z | x, c)    the instance posterior of each sample, given the action latent;
  p(z | c)       the instance prior, given the action latent;
  p(x | z, c)    an autoregressive LSTM decoder that starts from the sample's real first state
                 (or an MLP from that state, z and c to all the later ones: `FlatTrajectoryDecoder`;
                 for one-step samples, pictures, an MLP from z and c: `SampleDecoder`).
The ELBO per action is  E_q(c|D)[ sum_x E_q(z|x,c) log p(x|z,c) - KL(q(z|x,c) || p(z|c)) ]
- KL(q(c|D) || N(0, I)). An action's embedding is the mean of q(c | D) over its whole dataset.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from actgen.embedding.codecs import SampleCodec
from actgen.embedding.networks import (
    GaussianLayer,
    GlobalBatchNorm,
    ResidualMLP,
    gaussian_kl,
    make_encoder,
    relu_linear,
    reparameterise,
)


@dataclass
class ElboTerms:
    """The parts of the negative ELBO, each summed over the batch and divided by its sample count."""

    reconstruction: torch.Tensor
    """Mean log-likelihood of a sample's reconstruction (higher is better)."""
    kl_action: torch.Tensor
    kl_instance: torch.Tensor

    def loss(self, reconstruction_weight: float = 1.0, kl_weight: float = 1.0) -> torch.Tensor:
        """The training loss: β KL / w - w * reconstruction (w > 1 early in training, reference §1.3;
        β < 1 while the KL warms up)."""
        kl = self.kl_action + self.kl_instance
        return kl_weight * kl / reconstruction_weight - reconstruction_weight * self.reconstruction


class TrajectoryDecoder(nn.Module):
    """p(x | condition): from a trajectory's real first step, predicts each next step from the
    previous prediction (no teacher forcing), with an LSTM cell gated by the condition vector.

    With `predicts_change`, the network's output is added to the step it read, so that a step
    like the one before costs nothing to say (for inputs that are states, such as raw cells)."""

    def __init__(self, codec: SampleCodec, condition_dim: int, hidden: int, predicts_change: bool = False):
        super().__init__()
        self.predicts_change = predicts_change
        self.feedback = codec.feedback  # a function, so the codec's parameters belong to the model once
        self.condition = relu_linear(condition_dim, hidden)
        self.step_in = relu_linear(codec.features, hidden)
        self.step_mlp = ResidualMLP(hidden, 2)
        self.cell = nn.LSTMCell(hidden, hidden)
        self.out_mlp = ResidualMLP(hidden, 2)
        self.out = nn.Linear(hidden, codec.features)

    def forward(self, condition: torch.Tensor, inputs: torch.Tensor) -> torch.Tensor:
        """Predictions [N, T-1, features] of steps 1.. from conditions [N, C] and inputs [N, T, features]."""
        context = torch.relu(self.condition(condition))
        step, memory, predictions = inputs[:, 0], None, []
        for _ in range(inputs.shape[1] - 1):
            features = self.step_mlp(torch.relu(self.step_in(step)))
            memory = self.cell(context * features, memory)
            prediction = self.out(self.out_mlp(memory[0]))
            if self.predicts_change:
                prediction = prediction + step
            predictions.append(prediction)
            step = self.feedback(prediction)
        return torch.stack(predictions, dim=1)


class SampleDecoder(nn.Module):
    """p(x | condition) of one-step samples: the step's features from the condition alone, by an
    MLP (reference: `ObservationMLPDecoder`)."""

    def __init__(self, codec: SampleCodec, condition_dim: int, hidden: int):
        super().__init__()
        self.body = nn.Sequential(relu_linear(condition_dim, hidden), nn.ReLU(), ResidualMLP(hidden, 2), nn.Linear(hidden, codec.features))

    def forward(self, condition: torch.Tensor, inputs: torch.Tensor) -> torch.Tensor:
        """Predictions [N, 1, features] from conditions [N, C] (the inputs [N, 1, features] are not read)."""
        return self.body(condition).unsqueeze(1)


class FlatTrajectoryDecoder(nn.Module):
    """p(x | condition) of fixed-length trajectories in one pass: an MLP from the condition and the
    trajectory's real first step to all the steps after it, side by side (`embedding.decoder =
    "mlp"`, beyond the reference). A grid-world HVAE batch costs a third of the FLOPs it costs
    with `TrajectoryDecoder` (docs/gridworld.md, "A decoder in one pass"); no prediction is read back.

    With `predicts_change`, its outputs are the changes from step to step, added up from the first
    step (each step is the one before plus its change, as in `TrajectoryDecoder`)."""

    def __init__(self, codec: SampleCodec, condition_dim: int, hidden: int, steps: int, predicts_change: bool = False):
        super().__init__()
        self.predicts_change = predicts_change
        self.steps = steps
        self.features = codec.features
        self.body = nn.Sequential(relu_linear(condition_dim + codec.features, hidden), nn.ReLU(), ResidualMLP(hidden, 2),
                                  nn.Linear(hidden, (steps - 1) * codec.features))

    def forward(self, condition: torch.Tensor, inputs: torch.Tensor) -> torch.Tensor:
        """Predictions [N, T-1, features] of steps 1.. from conditions [N, C] and inputs [N, T, features]."""
        if inputs.shape[1] != self.steps:
            raise ValueError(f"the flat trajectory decoder predicts {self.steps} steps, got {inputs.shape[1]}")
        first = inputs[:, 0]
        prediction = self.body(torch.cat([condition, first], dim=-1)).unflatten(-1, (self.steps - 1, self.features))
        if self.predicts_change:
            prediction = first.unsqueeze(1) + prediction.cumsum(dim=1)
        return prediction


Decoder = TrajectoryDecoder | FlatTrajectoryDecoder | SampleDecoder


def make_decoder(codec: SampleCodec, condition_dim: int, hidden: int, predicts_change: bool = False, kind: str = "lstm",
                 steps: int | None = None) -> Decoder:
    """The decoder that fits `codec`'s samples: one step from the condition, or the steps after
    the first, autoregressive (`kind` "lstm") or in one pass ("mlp", which needs `steps`)."""
    if not codec.autoregressive:
        return SampleDecoder(codec, condition_dim, hidden)
    if kind == "lstm":
        return TrajectoryDecoder(codec, condition_dim, hidden, predicts_change)
    if kind == "mlp":
        if steps is None:
            raise ValueError("the flat trajectory decoder needs the trajectories' length")
        return FlatTrajectoryDecoder(codec, condition_dim, hidden, steps, predicts_change)
    raise ValueError(f"unknown trajectory decoder {kind!r}")


class StatisticNetwork(nn.Module):
    """q(c | D): a transform of each sample's features, mean-pooled over the dataset, to a Gaussian."""

    def __init__(self, in_features: int, width: int, action_dim: int, batch_norm: bool = False):
        super().__init__()
        self.pre_pool = nn.Sequential(relu_linear(in_features, width), nn.ReLU(), ResidualMLP(width, 2), nn.Linear(width, width))
        self.post_pool = nn.Sequential(ResidualMLP(width, 3), nn.Linear(width, 2 * action_dim))
        self.norm = GlobalBatchNorm() if batch_norm else nn.Identity()

    def forward(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Sample features [..., S, in] to the mean and log-variance of c, each [..., action_dim]."""
        return self.from_pooled(self.pre_pool(features).mean(dim=-2))

    def from_pooled(self, pooled: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mean, logvar = self.norm(self.post_pool(pooled)).chunk(2, dim=-1)
        return mean, logvar


class InstanceNetwork(nn.Module):
    """A Gaussian over z from an input vector: the posterior q(z | h, c) or the prior p(z | c)."""

    def __init__(self, in_features: int, hidden: int, instance_dim: int, batch_norm: bool = False):
        super().__init__()
        self.body = nn.Sequential(relu_linear(in_features, hidden), nn.ReLU(), ResidualMLP(hidden, 2), ResidualMLP(hidden, 2))
        self.head = GaussianLayer(hidden, instance_dim, batch_norm)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.head(self.body(x))


class HierarchicalVAE(nn.Module):
    def __init__(self, codec: SampleCodec, action_dim: int, instance_dim: int, encoder_dim: int, hidden_dim: int, statistic_dim: int,
                 latent_batch_norm: bool = False, decoder_predicts_change: bool = False, encoder: str = "lstm", steps: int | None = None,
                 decoder: str = "lstm"):
        super().__init__()
        self.codec = codec
        self.action_dim = action_dim
        self.encoder = make_encoder(encoder, codec.features, encoder_dim, steps)
        self.statistic = StatisticNetwork(encoder_dim, statistic_dim, action_dim, latent_batch_norm)
        self.posterior = InstanceNetwork(encoder_dim + action_dim, hidden_dim, instance_dim, latent_batch_norm)
        self.prior = InstanceNetwork(action_dim, hidden_dim, instance_dim, latent_batch_norm)
        self.decoder = make_decoder(codec, instance_dim + action_dim, hidden_dim, decoder_predicts_change, decoder, steps)

    def elbo_terms(self, raw: torch.Tensor, dataset_size: int | None = None) -> ElboTerms:
        """The ELBO of a batch of action datasets, raw [B actions, S samples, *sample shape], per sample.

        When the S samples are drawn from a dataset of `dataset_size` samples per action, the
        reconstruction and instance terms of the S samples estimate those of the whole dataset,
        while q(c | D) pays its KL once per dataset: per sample, KL(c) / dataset_size. (Weighting
        it by 1 / S instead would make the action latent S / dataset_size times dearer than the
        paper's Eq. 1, and small subsamples then leave it unused.)
        """
        actions, samples = raw.shape[:2]
        x = self.codec.inputs(raw)
        h = self.encoder(x.flatten(0, 1)).unflatten(0, (actions, samples))
        c_mean, c_logvar = self.statistic(h)
        c = reparameterise(c_mean, c_logvar).unsqueeze(1).expand(-1, samples, -1)
        z_mean, z_logvar = self.posterior(torch.cat([h, c], dim=-1))
        z = reparameterise(z_mean, z_logvar)
        prior_mean, prior_logvar = self.prior(c)
        condition = torch.cat([z, c], dim=-1).flatten(0, 1)
        prediction = self.decoder(condition, x.flatten(0, 1)).unflatten(0, (actions, samples))
        count = actions * samples
        return ElboTerms(
            reconstruction=self.codec.log_likelihood(prediction, raw).sum() / count,
            kl_action=gaussian_kl(c_mean, c_logvar).sum() / (actions * (dataset_size or samples)),
            kl_instance=gaussian_kl(z_mean, z_logvar, prior_mean, prior_logvar).sum() / count,
        )

    @torch.no_grad()
    def embed(self, raw: torch.Tensor, batch_samples: int = 4096) -> torch.Tensor:
        """The posterior mean of c for one action's whole dataset, raw [S, *sample shape]: [action_dim]."""
        pooled = torch.zeros(self.statistic.post_pool[-1].in_features, device=raw.device)
        for start in range(0, len(raw), batch_samples):
            h = self.encoder(self.codec.inputs(raw[start : start + batch_samples]))
            pooled += self.statistic.pre_pool(h).sum(dim=0)
        mean, _ = self.statistic.from_pooled(pooled / len(raw))
        return mean
