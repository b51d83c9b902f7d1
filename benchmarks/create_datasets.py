"""How fast the CREATE probe datasets are made: samples per second on one core, state and video.

    python benchmarks/create_datasets.py [--stride 13] [--samples 16]

Measures every `stride`-th tool (all types, in id order) for `samples` samples each, in this one
process, then projects the time of each preset's datasets (all 2,366 tools, and the gran1
training tools alone) on its `create.dataset.workers` processes. The real thing, with progress:
`actgen datasets --env create --preset local --run DIR`.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from actgen.config import load_config
from actgen.envs.create import datasets
from actgen.envs.create.catalog import NUM_TOOLS
from actgen.splits import reference_splits


def rate(kind: str, tool_ids: np.ndarray, samples: int) -> float:
    """Samples per second."""
    start = time.perf_counter()
    if kind == "state":
        datasets.state_samples(tool_ids, samples, seed=0)
    else:
        datasets.video_samples(tool_ids, samples, seed=0, resolution=48)
    return len(tool_ids) * samples / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stride", type=int, default=13, help="measure every stride-th tool")
    parser.add_argument("--samples", type=int, default=16, help="samples per measured tool")
    args = parser.parse_args()
    tool_ids = np.arange(0, NUM_TOOLS, args.stride)
    rates = {kind: rate(kind, tool_ids, args.samples) for kind in ("state", "video")}
    for kind, value in rates.items():
        print(f"{kind:<6} {value:8.0f} samples/s on one core ({len(tool_ids)} tools x {args.samples} samples)")
    training = len(reference_splits("create_gran1").train)
    print(f"\nprojected minutes on each preset's workers: {'state':>13} {'(gran1 train)':>14} {'video':>8}")
    for preset in ("smoke", "local", "paper"):
        dataset = load_config("create", preset).create.dataset
        state = dataset.trajectories_per_action / rates["state"] / dataset.workers / 60
        video = dataset.video_trajectories_per_action / rates["video"] / dataset.workers / 60
        print(f"{preset:<7} {dataset.workers:>3} workers {'':>22} {NUM_TOOLS * state:>13.1f} {training * state:>14.1f} {NUM_TOOLS * video:>8.1f}")

if __name__ == "__main__":
    main()
