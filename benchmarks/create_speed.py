"""Agent steps per second of one CREATE env on one core, with image and with state observations.

    python benchmarks/create_speed.py [--seconds 5]

A random policy over the default action set (50 training tools of the gran1 split, placed
uniformly in [-1, 1]²); episodes are reset as they end. Each figure is one process on one core.
"""

from __future__ import annotations

import argparse
import time

from actgen.envs.create.env import CreateEnv
from actgen.envs.create.levels import LEVELS


def steps_per_second(level: str, observation: str, seconds: float, seed: int = 0) -> tuple[float, int]:
    env = CreateEnv(level, observation=observation)
    env.reset(seed=seed)
    env.action_space.seed(seed)
    steps = episodes = 0
    start = time.perf_counter()
    while time.perf_counter() - start < seconds:
        *_, terminated, truncated, _ = env.step(env.action_space.sample())
        steps += 1
        if terminated or truncated:
            episodes += 1
            env.reset()
    return steps / (time.perf_counter() - start), episodes


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=5.0, help="time per level and observation kind")
    args = parser.parse_args()
    print(f"{'level':<10} {'observation':<12} {'steps/s':>9} {'episodes':>9}")
    for level in LEVELS:
        for observation in ("image", "state"):
            rate, episodes = steps_per_second(level, observation, args.seconds)
            print(f"{level:<10} {observation:<12} {rate:>9.0f} {episodes:>9}")


if __name__ == "__main__":
    main()
