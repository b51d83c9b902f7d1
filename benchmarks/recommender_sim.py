"""How fast the recommender simulator steps on one core: user-steps per second.

    python benchmarks/recommender_sim.py [--users 256 1024] [--seconds 5]

Random choices from sets of 500 training products (the training setting), through the same
`VectorEnv.step` actors call, episode resets and set draws included. Pins itself to one core.
Prints one line per number of users, and the single-user gymnasium env.
"""

from __future__ import annotations

import argparse
import os
import resource
import time

import numpy as np

from actgen.envs.action_sets import UniformSets
from actgen.envs.recommender.env import RecommenderEnv, RecommenderVector
from actgen.splits import reference_splits

TRAIN_SET_SIZE = 500
WARMUP_STEPS = 20


def vector_rate(users: int, seconds: float, sampler: UniformSets) -> tuple[float, int]:
    """User-steps per second of `users` users, and how many episodes ended while measuring."""
    env = RecommenderVector(users, sampler)
    env.reset(seed=0)
    choices = np.random.default_rng(1).integers(0, TRAIN_SET_SIZE, size=(256, users))
    for step in range(WARMUP_STEPS):
        env.step(choices[step])
    steps = episodes = 0
    start = time.perf_counter()
    while time.perf_counter() - start < seconds:
        for row in choices:
            episodes += len(env.step(row).episodes)
        steps += len(choices)
    return steps * users / (time.perf_counter() - start), episodes


def gym_rate(seconds: float, sampler: UniformSets) -> float:
    """Steps per second of one gymnasium env (one user), resets included."""
    env = RecommenderEnv(sampler)
    env.reset(seed=0)
    choices = np.random.default_rng(1).integers(0, TRAIN_SET_SIZE, size=4096)
    steps = 0
    start = time.perf_counter()
    while time.perf_counter() - start < seconds:
        for choice in choices:
            _, _, terminated, truncated, _ = env.step(choice)
            if terminated or truncated:
                env.reset()
        steps += len(choices)
    return steps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--users", type=int, nargs="+", default=[256, 1024])
    parser.add_argument("--seconds", type=float, default=5.0, help="measuring time per setting")
    args = parser.parse_args()
    core = min(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {core})
    sampler = UniformSets(reference_splits("reco_rnd").train, TRAIN_SET_SIZE)
    print(f"recommender simulator, one core (cpu {core}), random choices from sets of {TRAIN_SET_SIZE}")
    for users in args.users:
        rate, episodes = vector_rate(users, args.seconds, sampler)
        print(f"  vector env, {users:>5} users: {rate:>12,.0f} user-steps/s  ({episodes} episodes ended)")
    print(f"  gymnasium env,   1 user: {gym_rate(args.seconds, sampler):>12,.0f} steps/s")
    peak_mib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"  peak memory: {peak_mib:.0f} MiB")


if __name__ == "__main__":
    main()
