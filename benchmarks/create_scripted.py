"""Success rates of the scripted tool sequences and of a random policy, over seeded episodes.

    python benchmarks/create_scripted.py [--episodes 100]

Scripted: `actgen.envs.create.scripted` with every tool available. Random: the default action set
(50 training tools of the gran1 split, a new set each episode), tool and placement uniform.
Episode i uses seed i in both; a success is an episode whose target reached the goal.
"""

from __future__ import annotations

import argparse
import time

from actgen.envs.create.env import CreateEnv
from actgen.envs.create.scripted import SCRIPTS, play, scripted_env


def scripted_successes(level: str, episodes: int) -> int:
    env, script = scripted_env(level, observation="state"), SCRIPTS[level]()
    return int(sum(play(env, script, seed) for seed in range(episodes)))


def random_successes(level: str, episodes: int) -> int:
    env = CreateEnv(level, observation="state")
    solved = 0
    for seed in range(episodes):
        env.reset(seed=seed)
        env.action_space.seed(seed)
        while True:
            *_, terminated, truncated, info = env.step(env.action_space.sample())
            if terminated or truncated:
                solved += int(info["score"])
                break
    return solved


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=100, help="scripted episodes per level")
    parser.add_argument("--random-episodes", type=int, default=1000, help="random-policy episodes per level")
    args = parser.parse_args()
    print(f"{'level':<10} {'scripted':>16} {'random':>16} {'seconds':>8}")
    for level in SCRIPTS:
        start = time.perf_counter()
        scripted = scripted_successes(level, args.episodes)
        random = random_successes(level, args.random_episodes)
        print(f"{level:<10} {scripted:>7} / {args.episodes:<6} {random:>7} / {args.random_episodes:<6} {time.perf_counter() - start:>8.1f}")


if __name__ == "__main__":
    main()
