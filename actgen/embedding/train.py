"""Training an embedder on the training actions' datasets, with checkpoints to resume from."""

from __future__ import annotations

import io
import time
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import torch
from torch import nn
from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn
from tqdm import tqdm

from actgen.config import EmbeddingConfig
from actgen.embedding.fingerprint import same_embedder
from actgen.embedding.hvae import ElboTerms
from actgen.errors import UserError
from actgen.fileio import atomic_write_bytes
from actgen.stages import advance, check_stop


@dataclass
class TrainingReport:
    epochs: int
    batches: int
    seconds: float
    trajectories_per_second: float
    loss: float
    reconstruction: float
    kl_action: float
    kl_instance: float


# Adam steps all parameters at once (foreach: one kernel per operation, not one per tensor), which on
# the CPU does the same float operations in the same order: the same weights bit for bit
# (tests/test_embedding.py), the clamp and step of the grid world's 73 tensors in 1.3-1.45 ms
# against 1.7-1.8 ms (one thread; 1-2% of a batch). RAdam's foreach kernel rounds differently
# from its loop, so it keeps the loop, and the embeddings its presets have been scored with.
OPTIMIZERS = {"radam": partial(torch.optim.RAdam, foreach=False), "adam": partial(torch.optim.Adam, foreach=True)}


def check_batches_fit(config: EmbeddingConfig, train_actions: int, samples_per_action: int) -> None:
    """Refuse, in one line, batches larger than the training actions or their datasets."""
    if config.samples_per_action > samples_per_action:
        raise UserError(
            f"embedding.samples_per_action = {config.samples_per_action} exceeds the {samples_per_action} samples per action in the dataset"
        )
    if config.batch_actions > train_actions:
        raise UserError(f"embedding.batch_actions = {config.batch_actions} exceeds the {train_actions} training actions")


def reconstruction_weight(epoch: int) -> float:
    """w = 1 + 0.5^epoch: reconstruction up-weighted and KL down-weighted in the first epochs."""
    return 1.0 + 0.5**epoch


def kl_weight(batch: int, warmup_batches: int) -> float:
    """β of the KL terms at training batch `batch` (from 0): linear from 0 to 1 over the warm-up."""
    return min(1.0, batch / warmup_batches) if warmup_batches else 1.0


class EmbedderTrainer:
    """Trains an embedder with RAdam (or Adam) and elementwise gradient clamping, one epoch being as many
    batches as there are full batches of training actions.

    `data` holds every training action's samples, [A actions, N samples, T steps, ...]. A
    hierarchical model gets batches of `batch_actions` actions with `samples_per_action` samples
    each, drawn without replacement; a flat model gets as many trajectories, drawn from any actions.
    """

    def __init__(self, model: nn.Module, data: torch.Tensor, config: EmbeddingConfig, hierarchical: bool, seed: int,
                 checkpoint: Path, fingerprint: str):
        check_batches_fit(config, train_actions=data.shape[0], samples_per_action=data.shape[1])
        self.model = model
        self.data = data
        self.config = config
        self.hierarchical = hierarchical
        self.checkpoint = checkpoint
        self.fingerprint = fingerprint
        self.optimizer = OPTIMIZERS[config.optimizer](model.parameters(), lr=config.lr)
        self.generator = torch.Generator(device=data.device).manual_seed(seed)
        torch.manual_seed(seed)
        self.average = AveragedModel(model, multi_avg_fn=get_ema_multi_avg_fn(config.ema_decay), use_buffers=True) if config.ema_decay else None
        self.epoch = 0
        self.batches_per_epoch = data.shape[0] // config.batch_actions

    def trained_model(self) -> nn.Module:
        """The model to embed with: the moving average of the weights, or the weights themselves."""
        return self.average.module if self.average is not None else self.model

    def run(self, progress: bool = True) -> TrainingReport:
        """Train to `config.epochs`, from the checkpoint if there is one. Epochs done go to
        `actgen.stages`, which may stop the training between two batches (the checkpoint holds
        the last checkpointed epoch)."""
        self._resume()
        started, first_epoch = time.perf_counter(), self.epoch
        terms = None
        stage = f"{'hvae' if self.hierarchical else 'vae'} epochs"
        advance(stage, self.epoch, self.config.epochs)
        with tqdm(total=self.config.epochs, initial=self.epoch, desc=stage, disable=not progress) as bar:
            while self.epoch < self.config.epochs:
                terms = self._train_epoch()
                self.epoch += 1
                bar.update()
                bar.set_postfix(loss=f"{terms.loss().item():.3f}", recon=f"{terms.reconstruction.item():.3f}")
                if self.epoch % self.config.checkpoint_every == 0 or self.epoch == self.config.epochs:
                    self._save_checkpoint()
                advance(stage, self.epoch, self.config.epochs)
        seconds = time.perf_counter() - started
        batches = (self.epoch - first_epoch) * self.batches_per_epoch
        trajectories = batches * self.config.batch_actions * self.config.samples_per_action
        terms = terms or self._evaluate_batch()
        return TrainingReport(
            epochs=self.epoch,
            batches=batches,
            seconds=seconds,
            trajectories_per_second=trajectories / seconds if seconds > 0 else 0.0,
            loss=terms.loss().item(),
            reconstruction=terms.reconstruction.item(),
            kl_action=terms.kl_action.item(),
            kl_instance=terms.kl_instance.item(),
        )

    def _train_epoch(self) -> ElboTerms:
        self.model.train()
        weight = reconstruction_weight(self.epoch)
        order = torch.randperm(self.data.shape[0], generator=self.generator, device=self.data.device)
        for batch in range(self.batches_per_epoch):
            check_stop("embedder training")
            actions = order[batch * self.config.batch_actions : (batch + 1) * self.config.batch_actions]
            terms = self.model.elbo_terms(self._batch(actions), dataset_size=self.data.shape[1])
            beta = kl_weight(self.epoch * self.batches_per_epoch + batch, self.config.kl_warmup_batches)
            self.optimizer.zero_grad(set_to_none=True)
            terms.loss(weight, beta).backward()
            nn.utils.clip_grad_value_(self.model.parameters(), self.config.grad_clamp, foreach=True)
            self.optimizer.step()
            if self.average is not None:
                self.average.update_parameters(self.model)
        return terms

    @torch.no_grad()
    def _evaluate_batch(self) -> ElboTerms:
        self.model.eval()
        actions = torch.randperm(self.data.shape[0], generator=self.generator, device=self.data.device)[: self.config.batch_actions]
        return self.model.elbo_terms(self._batch(actions), dataset_size=self.data.shape[1])

    def _batch(self, actions: torch.Tensor) -> torch.Tensor:
        samples_per_action = self.data.shape[1]
        count = self.config.samples_per_action
        if self.hierarchical:
            # The `count` smallest of uniform keys, in order: argsort's first `count`, without the full sort.
            keys = torch.rand(len(actions), samples_per_action, generator=self.generator, device=self.data.device)
            samples = keys.topk(count, dim=1, largest=False).indices
            return self.data[actions[:, None], samples]
        total = len(actions) * count
        any_action = torch.randint(self.data.shape[0], (total,), generator=self.generator, device=self.data.device)
        any_sample = torch.randint(samples_per_action, (total,), generator=self.generator, device=self.data.device)
        return self.data[any_action, any_sample]

    def _save_checkpoint(self) -> None:
        state = {
            "fingerprint": self.fingerprint,
            "epoch": self.epoch,
            "model": self.model.state_dict(),
            "average": self.average.state_dict() if self.average is not None else {},
            "optimizer": self.optimizer.state_dict(),
            "generator": self.generator.get_state(),
            "torch_rng": torch.get_rng_state(),
        }
        buffer = io.BytesIO()
        torch.save(state, buffer)
        atomic_write_bytes(self.checkpoint, buffer.getvalue())

    def _resume(self) -> None:
        if not self.checkpoint.exists():
            return
        try:
            state = torch.load(self.checkpoint, map_location=self.data.device, weights_only=True)
        except Exception as error:  # torch raises many types for a damaged file
            raise UserError(f"corrupt embedder checkpoint {self.checkpoint}: {error}; delete it to train from scratch") from None
        if not same_embedder(state.get("fingerprint"), self.fingerprint):
            raise UserError(f"embedder checkpoint {self.checkpoint} was made with other settings; delete it to train from scratch")
        self.model.load_state_dict(state["model"])
        if self.average is not None:
            self.average.load_state_dict(state["average"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.generator.set_state(state["generator"].cpu())
        torch.set_rng_state(state["torch_rng"].cpu())
        self.epoch = int(state["epoch"])
