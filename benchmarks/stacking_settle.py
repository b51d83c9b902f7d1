"""Does an adaptive settle give the heights of the original's 300 steps? Per drop, from the same state.

    python benchmarks/stacking_settle.py [--episodes 40] [--threshold 0.05] [--still 3]

Each seeded episode drops 8 random shapes at random x on the two cylinders (fast engine, 300-step
settles). Before each settle the state is copied; the adaptive rule (every dropped shape slower than
`--threshold` on `--still` consecutive steps, at least 2 steps, at most 300) settles the copy. Prints
how far the copy's heights end from the 300-step heights (the largest difference over the shapes
on the floor, per drop) and the adaptive settle's mean length.
"""

from __future__ import annotations

import argparse
import copy

import numpy as np

from actgen.envs.stacking.config import SettleConfig
from actgen.envs.stacking.env import CYLINDER_IDS
from actgen.envs.stacking.shapes import NUM_SHAPES
from actgen.envs.stacking.tower import Tower

DROPS = 8
CYLINDER_X = 0.6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=40)
    parser.add_argument("--threshold", type=float, default=0.05)
    parser.add_argument("--still", type=int, default=3)
    args = parser.parse_args()
    adaptive = SettleConfig(mode="adaptive", speed_threshold=args.threshold, still_steps=args.still)
    differences, lengths = [], []
    for seed in range(args.episodes):
        rng = np.random.default_rng(seed)
        cylinder = int(rng.choice(CYLINDER_IDS))
        tower = Tower([cylinder, cylinder, *rng.choice(NUM_SHAPES, DROPS, replace=False)], SettleConfig(), 16)
        tower.place(0, -CYLINDER_X)
        tower.place(1, CYLINDER_X)
        tower.settle()
        for slot in range(2, 2 + DROPS):
            tower.place(slot, float(rng.uniform(-1.0, 1.0)))
            shortcut = copy.copy(tower)
            shortcut.data, shortcut.settle_rule = copy.copy(tower.data), adaptive
            lengths.append(shortcut.settle())
            tower.settle()
            differences.append(np.abs(shortcut.heights() - tower.heights()).max())
    differences = np.array(differences)
    print(
        f"{len(differences)} drops ({args.episodes} episodes), rule: speed < {args.threshold} on {args.still} steps: "
        f"adaptive settles {np.mean(lengths):.0f} steps on average ({np.mean(np.array(lengths) == 300):.0%} hit 300); "
        f"heights differ from 300 steps by > 1 mm in {np.mean(differences > 1e-3):.0%} of drops, > 1 cm in "
        f"{np.mean(differences > 1e-2):.0%}, > 10 cm in {np.mean(differences > 0.1):.0%} (largest {differences.max():.3f} m)"
    )


if __name__ == "__main__":
    main()
