"""How fast the stacking image datasets are made: views per second, and a whole preset's wall time.

    python benchmarks/stacking_datasets.py [--preset local] [--shapes 40] [--rate-only]

First renders the views of `--shapes` shapes in this process (one core) at the preset's image
size, then (unless `--rate-only`: the paper preset's dataset is 17 GB) generates the preset's
whole dataset (all 810 shapes, with the preset's workers) into a temporary run directory through
`actgen datasets`, and prints its wall time, size on disk and the peak memory of one process.
"""

from __future__ import annotations

import argparse
import resource
import tempfile
import time
from pathlib import Path

import numpy as np

from actgen.cli import main as actgen
from actgen.config import load_config
from actgen.envs.stacking import gl
from actgen.envs.stacking.datasets import shape_views


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="local")
    parser.add_argument("--shapes", type=int, default=40)
    parser.add_argument("--rate-only", action="store_true", help="skip generating the whole dataset")
    args = parser.parse_args()
    dataset = load_config("stacking", args.preset).stacking.dataset
    shape_ids = np.linspace(0, 809, args.shapes).astype(np.int64)
    start = time.perf_counter()
    shape_views(shape_ids, dataset.image_size, dataset.views_per_shape, seed=0)
    seconds = time.perf_counter() - start
    views = args.shapes * dataset.views_per_shape
    print(f"MuJoCo OpenGL backend: {gl.BACKEND}")
    print(f"one core: {views / seconds:.0f} views/s at {dataset.image_size} x {dataset.image_size} "
          f"({args.shapes} shapes x {dataset.views_per_shape} views in {seconds:.1f} s, a model built per shape)")
    if args.rate_only:
        return
    with tempfile.TemporaryDirectory() as run:
        start = time.perf_counter()
        actgen(["datasets", "--env", "stacking", "--preset", args.preset, "--run", run, "--quiet"])
        seconds = time.perf_counter() - start
        size = sum(path.stat().st_size for path in Path(run).rglob("*.npy"))
    peak = max(resource.getrusage(who).ru_maxrss for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN))
    print(f"preset {args.preset}: 810 shapes x {dataset.views_per_shape} views with {dataset.workers} workers in "
          f"{seconds:.1f} s ({810 * dataset.views_per_shape / seconds:.0f} views/s), {size / 2**20:.0f} MiB, "
          f"peak memory of one process {peak / 1024:.0f} MiB")


if __name__ == "__main__":
    main()
