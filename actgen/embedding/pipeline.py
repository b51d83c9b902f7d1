"""From action datasets to `embeddings.npz`: the embedder's whole job, without the bus.

Handed an environment's actions (an `ActionSource`, which every `EnvSuite` is), it builds the
datasets if they are missing, trains the chosen embedder on the training actions only, embeds every
action (or takes the env's ground-truth features, or draws random vectors), clusters the training
embeddings, and writes, in the run directory:
`splits.npz`, `embeddings.npz` (see `actgen.embedding.table`), `embedder/model.safetensors` with
`embedder/model.json`, and `embedding_quality.json` (their paths: `actgen.runs.RunDir`).
"""

from __future__ import annotations

import json
import resource
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import safetensors.torch
import torch

from actgen.config import RunConfig
from actgen.devices import resolve_device
from actgen.embedding.clusters import equal_size_clusters
from actgen.embedding.codecs import SampleCodec
from actgen.embedding.fingerprint import embedder_fingerprint, same_embedder
from actgen.embedding.hvae import HierarchicalVAE
from actgen.embedding.table import EmbeddingTable
from actgen.embedding.train import EmbedderTrainer, TrainingReport
from actgen.datasets import ActionDataset
from actgen.embedding.vae import TrajectoryVAE
from actgen.errors import UserError
from actgen.fileio import atomic_write_bytes, atomic_write_json
from actgen.runs import RunDir
from actgen.splits import Splits


RANDOM_STREAM = 7
"""Spawn key of the random embeddings' draws, apart from the other streams of the run's seed."""


class ActionSource(Protocol):
    """What the embedder needs to know of an environment's actions (`actgen.envs.suite.EnvSuite` has it all)."""

    num_actions: int

    def check(self, run: RunConfig) -> None: ...
    def splits(self, run: RunConfig) -> Splits: ...
    def generate_datasets(self, run: RunConfig, run_dir: Path, progress: bool = True) -> None: ...
    def dataset(self, run: RunConfig, run_dir: Path) -> ActionDataset: ...
    def ground_truth_features(self, run: RunConfig) -> np.ndarray: ...
    def sample_codec(self, run: RunConfig, dataset: ActionDataset, train_ids: np.ndarray) -> SampleCodec: ...
    def embedding_quality(self, run: RunConfig, vectors: np.ndarray, splits: Splits) -> dict[str, float]: ...


def build_embeddings(run: RunConfig, suite: ActionSource, run_dir: str | Path, progress: bool = True) -> EmbeddingTable:
    """The run's embeddings of `suite`'s actions: loaded when a finished embedder with the same
    settings is there, otherwise built (resuming an interrupted training)."""
    run_dir = Path(run_dir)
    files = RunDir(run_dir)
    suite.check(run)
    splits = suite.splits(run)
    splits.save(files.splits)
    existing = _finished_embeddings(run, suite, files)
    if existing is not None:
        if progress:
            print(f"embeddings already built in {files.embeddings} (model {existing.model_id})")
        return existing

    started = time.perf_counter()
    costs: dict[str, Any] = {}
    if run.embedding.method == "ground_truth":
        vectors = suite.ground_truth_features(run)
    elif run.embedding.method == "random":
        vectors = random_embeddings(suite.num_actions, run.embedding.action_dim, run.seed)
    else:
        suite.generate_datasets(run, run_dir, progress)
        costs["dataset_seconds"] = round(time.perf_counter() - started, 2)
        vectors, training = _learn(run, suite, suite.dataset(run, run_dir), splits, files, progress)
        costs["training"] = asdict(training)
    cluster_started = time.perf_counter()
    clusters = equal_size_clusters(vectors[splits.train], run.embedding.clusters, run.seed)
    costs["cluster_seconds"] = round(time.perf_counter() - cluster_started, 2)
    table = EmbeddingTable.build(vectors, splits, clusters, run.embedding.method)
    table.save(files.embeddings)

    quality = suite.embedding_quality(run, table.vectors, splits)
    costs["wall_seconds"] = round(time.perf_counter() - started, 2)
    costs["peak_rss_mib"] = _peak_rss_mib()
    report = {
        "env": run.env,
        "method": run.embedding.method,
        "model_id": table.model_id,
        **{name: round(value, 4) for name, value in quality.items()},
        "dim": table.dim,
        "cluster_sizes": np.bincount(clusters).tolist(),
        **costs,
    }
    atomic_write_json(files.embedding_quality, report)
    if progress:
        print(_summary(report))
    return table


def random_embeddings(num_actions: int, dim: int, seed: int) -> np.ndarray:
    """A standard Gaussian vector of `dim` per action, the same for the same seed: float32 [A, dim]."""
    return np.random.default_rng([seed, RANDOM_STREAM]).standard_normal((num_actions, dim)).astype(np.float32)


def _learn(run: RunConfig, suite: ActionSource, dataset: ActionDataset, splits: Splits, files: RunDir, progress: bool) -> tuple[np.ndarray, TrainingReport]:
    config = run.embedding
    device = resolve_device(config.device)
    torch.manual_seed(run.seed)
    data = torch.from_numpy(dataset.gather(splits.train))
    codec = suite.sample_codec(run, dataset, splits.train)
    model = make_model(run, codec, trajectory_steps(codec, data)).to(device)
    fingerprint = embedder_fingerprint(run, dataset)
    data = data.to(device)
    trainer = EmbedderTrainer(
        model, data, config, hierarchical=config.method == "hvae", seed=run.seed,
        checkpoint=files.embedder_checkpoint, fingerprint=fingerprint,
    )
    report = trainer.run(progress)
    model = trainer.trained_model().eval()
    vectors = np.stack([model.embed(torch.from_numpy(np.array(dataset.samples(a))).to(device)).cpu().numpy() for a in range(dataset.num_actions)])
    _save_model(model, files, {"method": config.method, "fingerprint": fingerprint, "embedding": config.model_dump()})
    return vectors, report


def trajectory_steps(codec: SampleCodec, data: torch.Tensor) -> int:
    """The steps T of the encoder's inputs [..., T, features] that `codec` makes of `data`'s
    samples, [A actions, N samples, T steps, *step] (a one-step sample, such as a picture, is one step)."""
    return data.shape[2] if codec.autoregressive else 1


def make_model(run: RunConfig, codec: SampleCodec, steps: int) -> torch.nn.Module:
    """The untrained embedder `run.embedding` describes, reading samples of `steps` steps through `codec`."""
    config = run.embedding
    if config.method == "hvae":
        return HierarchicalVAE(codec, config.action_dim, config.instance_dim, config.encoder_dim, config.hidden_dim, config.statistic_dim,
                               config.latent_batch_norm, config.decoder_predicts_change, config.encoder, steps, config.decoder)
    return TrajectoryVAE(codec, config.action_dim, config.encoder_dim, config.hidden_dim, config.decoder_predicts_change, config.encoder, steps,
                         config.decoder)


def _save_model(model: torch.nn.Module, files: RunDir, description: dict[str, Any]) -> None:
    tensors = {name: tensor.detach().cpu().contiguous() for name, tensor in model.state_dict().items()}
    atomic_write_bytes(files.embedder_model, safetensors.torch.save(tensors))
    atomic_write_json(files.embedder_description, description)


def _finished_embeddings(run: RunConfig, suite: ActionSource, files: RunDir) -> EmbeddingTable | None:
    """The embeddings in the run directory if they were made by a learned embedder with these settings."""
    description = files.embedder_description
    if not run.embedding.learned or not description.exists() or not files.embeddings.exists():
        return None
    saved = json.loads(description.read_text())
    if same_embedder(saved.get("fingerprint"), embedder_fingerprint(run, suite.dataset(run, files.path))) and saved["embedding"]["epochs"] == run.embedding.epochs:
        return EmbeddingTable.load(files.embeddings)
    adopted = files.adopted_embeddings()
    if adopted is not None:
        raise UserError(f"the embedder adopted from {adopted['run']} was trained with other settings than this run's; "
                        "start this run over (--restart) without --embeddings-from to train its own")
    return None


def _peak_rss_mib() -> float:
    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    children = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    return round(max(own, children) / 1024, 1)


def _summary(report: dict[str, Any]) -> str:
    lines = [f"embeddings ({report['env']}, {report['method']}, d={report['dim']}, model {report['model_id']}):"]
    for name, value in report.items():
        if name.endswith("_test"):
            lines.append(f"  {name:28s} {value:.4f}")
    lines.append(f"  cluster sizes                {report['cluster_sizes']}")
    lines.append(f"  wall {report['wall_seconds']:.1f} s, peak memory {report['peak_rss_mib']:.0f} MiB")
    return "\n".join(lines)
