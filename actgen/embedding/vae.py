"""The flat (non-hierarchical) VAE baseline (paper §5.1; reference §1.5).

A VAE over single trajectories, trained on trajectories of all training actions mixed together,
with a standard-normal prior and a decoder that sees only z. An action's embedding is the mean,
over its trajectories, of the posterior means of z.
"""

from __future__ import annotations

import torch
from torch import nn

from actgen.embedding.codecs import SampleCodec
from actgen.embedding.hvae import ElboTerms, make_decoder
from actgen.embedding.networks import gaussian_kl, make_encoder, reparameterise


class TrajectoryVAE(nn.Module):
    def __init__(self, codec: SampleCodec, latent_dim: int, encoder_dim: int, hidden_dim: int, decoder_predicts_change: bool = False,
                 encoder: str = "lstm", steps: int | None = None, decoder: str = "lstm"):
        super().__init__()
        self.codec = codec
        self.encoder = make_encoder(encoder, codec.features, encoder_dim, steps)
        self.posterior = nn.Linear(encoder_dim, 2 * latent_dim)
        self.decoder = make_decoder(codec, latent_dim, hidden_dim, decoder_predicts_change, decoder, steps)

    def elbo_terms(self, raw: torch.Tensor, dataset_size: int | None = None) -> ElboTerms:
        """The ELBO of a batch of samples, raw [N, *sample shape] (any mix of actions); every
        trajectory is its own datum, so `dataset_size` (of the hierarchical model's interface)
        plays no part."""
        x = self.codec.inputs(raw)
        mean, logvar = self.posterior(self.encoder(x)).chunk(2, dim=-1)
        prediction = self.decoder(reparameterise(mean, logvar), x)
        count = len(raw)
        return ElboTerms(
            reconstruction=self.codec.log_likelihood(prediction, raw).sum() / count,
            kl_action=torch.zeros((), device=raw.device),
            kl_instance=gaussian_kl(mean, logvar).sum() / count,
        )

    @torch.no_grad()
    def embed(self, raw: torch.Tensor, batch_samples: int = 4096) -> torch.Tensor:
        """The mean over one action's samples [S, *sample shape] of their posterior means."""
        total = None
        for start in range(0, len(raw), batch_samples):
            mean, _ = self.posterior(self.encoder(self.codec.inputs(raw[start : start + batch_samples]))).chunk(2, dim=-1)
            total = mean.sum(dim=0) if total is None else total + mean.sum(dim=0)
        return total / len(raw)
