"""Tower heights of the flat-first heuristic and of a random policy over the same seeded episodes.

    python benchmarks/stacking_policies.py [--episodes 100] [--observation state]

Episode i of both policies starts from `reset(seed=i)`, so both see the same cylinders and the
same 20 shapes (drawn from all 810). Prints the mean final tower height (the env's score), its
standard deviation and a 95% confidence interval of the mean, per policy.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from actgen.envs.stacking.env import StackingEnv
from actgen.envs.stacking.policies import FlatFirstPolicy, RandomPolicy, run_episode

Z_95 = 1.96


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--observation", choices=("state", "image"), default="state")
    args = parser.parse_args()
    env = StackingEnv(observation=args.observation)
    policies = {"flat-first heuristic": FlatFirstPolicy(env), "random": RandomPolicy(env, seed=0)}
    for name, policy in policies.items():
        start = time.perf_counter()
        scores = np.array([run_episode(env, policy, seed)[0] for seed in range(args.episodes)])
        half_width = Z_95 * scores.std(ddof=1) / np.sqrt(len(scores))
        print(
            f"{name:>20}: mean height {scores.mean():.3f} m (95% CI +-{half_width:.3f}), std {scores.std(ddof=1):.3f}, "
            f"median {np.median(scores):.3f}, over {args.episodes} episodes (seeds 0-{args.episodes - 1}), "
            f"{time.perf_counter() - start:.1f} s"
        )


if __name__ == "__main__":
    main()
