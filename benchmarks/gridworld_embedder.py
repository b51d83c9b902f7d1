"""The grid world's embedder alone: how well its embeddings describe the VALIDATION actions, as it trains.

    python benchmarks/gridworld_embedder.py --set gridworld.encoding=xy
    python benchmarks/gridworld_embedder.py --set gridworld.encoding=xy --set embedding.epochs=512 --every 128
    python benchmarks/gridworld_embedder.py --compare-file gw_st.emb   # also score a saved table of the reference's

Trains the HVAE of the `local` preset with the `--set` overrides on the training actions' datasets
(generated once into `--data`) on one torch thread, and every `--every` epochs embeds every
action and prints, for the validation actions (the test actions never steer a choice):
  total    R² of a linear probe (fitted on the training actions) of the total displacement;
  moves    the same for the five per-move displacements;
  nn-disp  the fraction of validation actions whose nearest training action (L2) has the same
           total displacement;
  nn-moves the mean fraction of the five moves that the nearest training action shares (0.25
           by chance);
  spread   the median over the embedding's dimensions of its standard deviation over the
           training actions (near 0: q(c | D) says the same for every action, it has collapsed);
and the embedder's training seconds so far (evaluation excluded). The ground-truth features'
figures are printed first for scale. Figures are printed, never asserted.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from actgen.config import load_config
from actgen.datasets import ActionDataset
from actgen.embedding.pipeline import make_model, trajectory_steps
from actgen.embedding.quality import linear_probe_r2, nearest_neighbour_agreement
from actgen.embedding.train import EmbedderTrainer
from actgen.envs.gridworld import datasets
from actgen.envs.gridworld.dynamics import NUM_ACTIONS, macro_moves
from actgen.envs.gridworld.suite import SUITE, ground_truth_features
from actgen.splits import Splits

PROGRESS_SAMPLES = 128
"""Samples per action the embeddings are made from between epochs (all of them at the end)."""


def validation_figures(vectors: np.ndarray, splits: Splits) -> dict[str, float]:
    features = ground_truth_features()
    total, moves = features[:, :2], features[:, 2:]
    train, val = splits.train, splits.val
    distances = ((vectors[val][:, None] - vectors[train][None]) ** 2).sum(-1)
    nearest = train[distances.argmin(axis=1)]
    move_ids = macro_moves(np.arange(NUM_ACTIONS))
    return {
        "total": linear_probe_r2(vectors, total, train, val),
        "moves": linear_probe_r2(vectors, moves, train, val),
        "nn-disp": nearest_neighbour_agreement(vectors, total, train, val),
        "nn-moves": float((move_ids[val] == move_ids[nearest]).mean()),
        "spread": float(np.median(vectors[train].std(axis=0))),
    }


def show(label: str, figures: dict[str, float]) -> str:
    return f"{label:>16s}  " + "  ".join(f"{name} {value:.3f}" for name, value in figures.items())


@torch.no_grad()
def embed_all(model: torch.nn.Module, dataset: ActionDataset, samples: int) -> np.ndarray:
    return np.stack([model.embed(torch.from_numpy(np.array(dataset.samples(a)[:samples]))).numpy() for a in range(NUM_ACTIONS)])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a setting of the local preset (repeatable)")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--every", type=int, default=0, help="epochs between validation figures (0: at the end only)")
    parser.add_argument("--data", type=Path, default=Path(tempfile.gettempdir()) / "actgen-gridworld-datasets")
    parser.add_argument("--compare-file", type=Path, help="a saved embedding table to score too (a torch file with `mem_keys` [1024, d])")
    args = parser.parse_args()
    torch.set_num_threads(1)
    run = load_config("gridworld", "local", args.set, seed=args.seed)
    splits = SUITE.splits(run)
    print(show("ground truth", validation_figures(ground_truth_features(), splits)))
    if args.compare_file:
        saved = torch.load(args.compare_file, map_location="cpu", weights_only=False)["mem_keys"]
        print(show(args.compare_file.stem, validation_figures(np.asarray(saved).reshape(NUM_ACTIONS, -1), splits)))

    dataset = datasets.generate_datasets(run.gridworld.dataset, run.seed, args.data / f"seed{run.seed}", progress=False)
    torch.manual_seed(run.seed)
    config = run.embedding
    data = torch.from_numpy(dataset.gather(splits.train))
    codec = SUITE.sample_codec(run, dataset, splits.train)
    model = make_model(run, codec, trajectory_steps(codec, data))
    every = args.every or config.epochs
    seconds = 0.0
    with tempfile.TemporaryDirectory() as scratch:
        for epochs in range(every, config.epochs + every, every):
            epochs = min(epochs, config.epochs)
            stage = config.model_copy(update={"epochs": epochs, "checkpoint_every": every})
            trainer = EmbedderTrainer(model, data, stage, hierarchical=config.method == "hvae", seed=run.seed, checkpoint=Path(scratch) / "checkpoint.pt", fingerprint="benchmark")
            started = time.perf_counter()
            report = trainer.run(progress=False)
            seconds += time.perf_counter() - started
            final = epochs == config.epochs
            vectors = embed_all(trainer.trained_model().eval(), dataset, dataset.manifest.samples_per_action if final else PROGRESS_SAMPLES)
            figures = validation_figures(vectors, splits)
            print(show(f"epoch {epochs}", figures) + f"  recon {report.reconstruction:.2f}  kl_c {report.kl_action:.3f}  kl_z {report.kl_instance:.2f}  train {seconds:.0f} s", flush=True)
    print(f"{config.epochs} epochs x {data.shape[0] // config.batch_actions} batches of {config.batch_actions} actions x {config.samples_per_action} samples: "
          f"{seconds:.1f} s of training on 1 thread")


if __name__ == "__main__":
    main()
