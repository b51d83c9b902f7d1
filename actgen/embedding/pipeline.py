"""From action datasets to `embeddings.npz`: the embedder's whole job, without the bus.

Handed an environment's actions (an `ActionSource`, which every `EnvSuite` is), it builds the
datasets if they are missing, trains the chosen embedder on the training actions only, embeds every action, clusters the training embeddings, and writes, in the run directory:
`splits.npz`, `embeddings.npz` (see `actgen.embedding.table`), `embedder/model.safetensors` with
`embedder/model.json`, and `embedding_quality.json`.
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
from actgen.datasets import ActionDataset
from actgen.devices import resolve_device
from actgen.embedding.clusters import equal_size_clusters
from actgen.embedding.codecs import SampleCodec
from actgen.embedding.hvae import HierarchicalVAE
from actgen.embedding.table import EmbeddingTable
from actgen.embedding.train import EmbedderTrainer, TrainingReport
from actgen.embedding.vae import TrajectoryVAE
from actgen.fileio import atomic_write_bytes, atomic_write_json
from actgen.splits import Splits

EMBEDDINGS_FILE = "embeddings.npz"
QUALITY_FILE = "embedding_quality.json"
MODEL_DIR = "embedder"


class ActionSource(Protocol):
    """What the embedder needs to know of an environment's actions (`actgen.envs.suite.EnvSuite` has it all)."""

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
    suite.check(run)
    splits = suite.splits(run)
    splits.save(run_dir / "splits.npz")
    existing = _finished_embeddings(run, suite, run_dir)
    if existing is not None:
        if progress:
            print(f"embeddings already built in {run_dir / EMBEDDINGS_FILE} (model {existing.model_id})")
        return existing

    started = time.perf_counter()
    costs: dict[str, Any] = {}
    if run.embedding.method == "ground_truth":
        vectors = suite.ground_truth_features(run)
    else:
        suite.generate_datasets(run, run_dir, progress)
        costs["dataset_seconds"] = round(time.perf_counter() - started, 2)
        vectors, training = _learn(run, suite, suite.dataset(run, run_dir), splits, run_dir, progress)
        costs["training"] = asdict(training)
    cluster_started = time.perf_counter()
    clusters = equal_size_clusters(vectors[splits.train], run.embedding.clusters, run.seed)
    costs["cluster_seconds"] = round(time.perf_counter() - cluster_started, 2)
    table = EmbeddingTable.build(vectors, splits, clusters, run.embedding.method)
    table.save(run_dir / EMBEDDINGS_FILE)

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
    atomic_write_json(run_dir / QUALITY_FILE, report)
    if progress:
        print(_summary(report))
    return table


def _learn(run: RunConfig, suite: ActionSource, dataset: ActionDataset, splits: Splits, run_dir: Path, progress: bool) -> tuple[np.ndarray, TrainingReport]:
    config = run.embedding
    device = resolve_device(config.device)
    torch.manual_seed(run.seed)
    model = _make_model(run, suite.sample_codec(run, dataset, splits.train)).to(device)
    fingerprint = _fingerprint(run, dataset)
    data = torch.from_numpy(dataset.gather(splits.train)).to(device)
    trainer = EmbedderTrainer(
        model, data, config, hierarchical=config.method == "hvae", seed=run.seed,
        checkpoint=run_dir / MODEL_DIR / "checkpoint.pt", fingerprint=fingerprint,
    )
    report = trainer.run(progress)
    model = trainer.trained_model().eval()
    vectors = np.stack([model.embed(torch.from_numpy(np.array(dataset.samples(a))).to(device)).cpu().numpy() for a in range(dataset.num_actions)])
    _save_model(model, run_dir / MODEL_DIR, {"method": config.method, "fingerprint": fingerprint, "embedding": config.model_dump()})
    return vectors, report


def _make_model(run: RunConfig, codec: SampleCodec) -> torch.nn.Module:
    config = run.embedding
    if config.method == "hvae":
        return HierarchicalVAE(codec, config.action_dim, config.instance_dim, config.encoder_dim, config.hidden_dim, config.statistic_dim)
    return TrajectoryVAE(codec, config.action_dim, config.encoder_dim, config.hidden_dim)


def _fingerprint(run: RunConfig, dataset: ActionDataset) -> str:
    """What a trained embedder depends on (training length excluded, so that it can be extended)."""
    settings = run.embedding.model_dump(exclude={"epochs", "checkpoint_every", "device", "clusters"})
    return json.dumps({"seed": run.seed, "embedding": settings, "env": run.env_section().model_dump(), "dataset": dataset.manifest.to_json()}, sort_keys=True)


def _save_model(model: torch.nn.Module, directory: Path, description: dict[str, Any]) -> None:
    tensors = {name: tensor.detach().cpu().contiguous() for name, tensor in model.state_dict().items()}
    atomic_write_bytes(directory / "model.safetensors", safetensors.torch.save(tensors))
    atomic_write_json(directory / "model.json", description)


def _finished_embeddings(run: RunConfig, suite: ActionSource, run_dir: Path) -> EmbeddingTable | None:
    """The embeddings in `run_dir` if they were made by a learned embedder with these settings."""
    description = run_dir / MODEL_DIR / "model.json"
    if run.embedding.method == "ground_truth" or not description.exists() or not (run_dir / EMBEDDINGS_FILE).exists():
        return None
    saved = json.loads(description.read_text())
    if saved.get("fingerprint") != _fingerprint(run, suite.dataset(run, run_dir)) or saved["embedding"]["epochs"] != run.embedding.epochs:
        return None
    return EmbeddingTable.load(run_dir / EMBEDDINGS_FILE)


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
