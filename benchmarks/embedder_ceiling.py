"""How close the grid world's HVAE comes to what this CPU can do: the embedder is most of the
`local` preset's wall time, and no change of its code alone can make it cheaper than its FLOPs.

Printed, all measured in this one run, for one training batch of the `local` preset (128 actions
x 8 samples of raw-cell trajectories):
- the FLOPs of the batch's forward and backward pass (matrix products, counted by torch from the
  model's shapes);
- the seconds of one whole training batch (draw, forward, backward, clamp, Adam, moving average),
  the median of `--repeats`, on 1 and 2 torch threads (the embedder runs alone, on both);
- the FLOP/s the machine attains on the batch's typical products: the decoder's LSTM gates
  ([1,024 x 64] x [64 x 256], the products of 64-wide layers over the batch's rows), and a large
  square product (the BLAS's best case);
- the fraction of those the batch reaches, and what the preset's batches cost at that rate.

    python benchmarks/embedder_ceiling.py
    python benchmarks/embedder_ceiling.py --repeats 40
    python benchmarks/embedder_ceiling.py --set embedding.decoder=mlp   # a setting of the preset changed
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import torch
from learner_ceiling import SQUARE, matmul_flops_per_second, median_seconds
from torch.utils.flop_counter import FlopCounterMode

from actgen.config import load_config
from actgen.embedding.pipeline import make_model, trajectory_steps
from actgen.embedding.train import EmbedderTrainer
from actgen.envs.gridworld import datasets
from actgen.envs.gridworld.suite import SUITE

THREADS = (1, 2)


def trainer(folder: Path, overrides: list[str]) -> EmbedderTrainer:
    """The local preset's HVAE trainer (with `overrides`) over seed 1's training datasets, after one warm-up epoch."""
    run = load_config("gridworld", "local", overrides, seed=1)
    splits = SUITE.splits(run)
    dataset = datasets.generate_datasets(run.gridworld.dataset, run.seed, folder / "datasets", progress=False)
    data = torch.from_numpy(dataset.gather(splits.train))
    codec = SUITE.sample_codec(run, dataset, splits.train)
    model = make_model(run, codec, trajectory_steps(codec, data))
    config = run.embedding.model_copy(update={"checkpoint_every": run.embedding.epochs})
    trained = EmbedderTrainer(model, data, config, hierarchical=True, seed=run.seed, checkpoint=folder / "embedder.pt", fingerprint="benchmark")
    trained._train_epoch()
    return trained


def batch_flops(trained: EmbedderTrainer) -> float:
    batch = trained._batch(torch.arange(trained.config.batch_actions))
    with FlopCounterMode(display=False) as counter:
        trained.model.elbo_terms(batch, dataset_size=trained.data.shape[1]).loss().backward()
    trained.model.zero_grad(set_to_none=True)
    return counter.get_total_flops()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=15, help="epochs timed per thread count (each of the preset's 4 batches)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a setting of the local preset (repeatable)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        trained = trainer(Path(folder), args.set)
        flops = batch_flops(trained)
        batches = trained.config.epochs * trained.batches_per_epoch
        rows = trained.config.batch_actions * trained.config.samples_per_action
        hidden = trained.config.hidden_dim
        print(f"grid world local preset HVAE ({trained.config.decoder} decoder): {rows:,} trajectories a batch, {batches:,} batches; "
              f"{flops / 1e9:.2f} GFLOP a batch (forward and backward)")
        for threads in THREADS:
            torch.set_num_threads(threads)
            batch = median_seconds(trained._train_epoch, args.repeats) / trained.batches_per_epoch
            gates = matmul_flops_per_second(rows, hidden, 4 * hidden, args.repeats)
            square = matmul_flops_per_second(SQUARE, SQUARE, SQUARE, args.repeats)
            print(f"{threads} thread(s): {1000 * batch:.1f} ms a batch, {flops / batch / 1e9:.1f} GFLOP/s; "
                  f"attainable: LSTM gates [{rows} x {hidden}] x [{hidden} x {4 * hidden}] {gates / 1e9:.1f} GFLOP/s, "
                  f"a {SQUARE}-square product {square / 1e9:.1f} GFLOP/s")
            print(f"  the batch reaches {flops / batch / gates:.0%} of the gates' rate and {flops / batch / square:.0%} of the square's; "
                  f"the preset's batches take {batches * batch / 60:.1f} min, {batches * flops / gates / 60:.1f} at the gates' rate, "
                  f"{batches * flops / square / 60:.1f} at the square's")


if __name__ == "__main__":
    main()
