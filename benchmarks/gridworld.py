"""Grid-world speed: env steps per second (gym and vectorised) and action-dataset generation rate.

    python benchmarks/gridworld.py                 # every section
    python benchmarks/gridworld.py --only vector   # one section
    python benchmarks/gridworld.py --seconds 5     # longer measurements, steadier figures

A step is one macro-action (five primitive moves). Figures are printed, never asserted.
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import gymnasium as gym
import numpy as np

from actgen.config import load_config
import actgen.envs  # noqa: F401  (registers actgen/Gridworld-v0)
from actgen.envs.gridworld.config import GridDatasetConfig
from actgen.envs.gridworld.datasets import generate_datasets
from actgen.envs.gridworld.dynamics import NUM_ACTIONS
from actgen.envs.gridworld.env import GridworldVector

VECTOR_SIZES = (1, 16, 256)
BATCH_STEPS = 256
"""Steps between clock reads: small against a measurement, large against the cost of reading it."""


def per_second(run_batch: Callable[[], int], seconds: float) -> float:
    """Call `run_batch` (it returns how many items it did) for at least `seconds`: items per second."""
    run_batch()  # warm up: first-call allocations and imports stay out of the figure
    items, start = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - start) < seconds:
        items += run_batch()
    return items / elapsed


def gym_env(seconds: float) -> None:
    """One `gym.make("actgen/Gridworld-v0")` env, with gymnasium's default wrappers, random actions."""
    env = gym.make("actgen/Gridworld-v0")
    env.reset(seed=0)
    rng = np.random.default_rng(0)

    def batch() -> int:
        for action in rng.integers(NUM_ACTIONS, size=BATCH_STEPS):
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                env.reset()
        return BATCH_STEPS

    print(f"gym env (single)          {per_second(batch, seconds):12,.0f} steps/s")


def vector_env(seconds: float) -> None:
    """`GridworldVector` with all 1024 actions available, random choices, autoreset included."""
    for num_envs in VECTOR_SIZES:
        env = GridworldVector(num_envs)
        env.reset(seed=0)
        choices = np.random.default_rng(0).integers(NUM_ACTIONS, size=(BATCH_STEPS, num_envs))

        def batch() -> int:
            for row in choices:
                env.step(row)
            return BATCH_STEPS * num_envs

        print(f"vector env, {num_envs:4d} envs     {per_second(batch, seconds):12,.0f} env steps/s")


def datasets(seconds: float) -> None:
    """Writing the whole dataset (1024 actions) to a temporary directory, at the default and `local` sizes."""
    configs = {"default": GridDatasetConfig(), "local preset": load_config("gridworld", "local").gridworld.dataset}
    for name, config in configs.items():
        if name != "default" and config == configs["default"]:
            print(f"dataset, {name:12s}     same settings as the default")
            continue
        trajectories = NUM_ACTIONS * config.trajectories_per_action
        with tempfile.TemporaryDirectory() as directory:
            start = time.perf_counter()
            generate_datasets(config, seed=0, directory=Path(directory), progress=False)
            elapsed = time.perf_counter() - start
            size = sum(path.stat().st_size for path in Path(directory).iterdir())
        print(
            f"dataset, {name:12s}     {trajectories / elapsed:12,.0f} trajectories/s "
            f"({trajectories:,} in {elapsed:.2f} s, {size / 2**20:.1f} MiB, {config.workers} worker(s))"
        )


SECTIONS: dict[str, Callable[[float], None]] = {"gym": gym_env, "vector": vector_env, "datasets": datasets}
"""Each section prints its own figures. A new measurement (such as HVAE training throughput in
trajectories/s) is one more function of `seconds` added here."""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", choices=sorted(SECTIONS), action="append", help="run only this section (repeatable)")
    parser.add_argument("--seconds", type=float, default=2.0, help="length of each rate measurement (default 2)")
    args = parser.parse_args()
    print(f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, numpy {np.__version__}, gymnasium {gym.__version__}")
    for name in args.only or SECTIONS:
        SECTIONS[name](args.seconds)


if __name__ == "__main__":
    main()
