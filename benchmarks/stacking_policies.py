"""Tower heights of the flat-first heuristic and of a random policy, under the original's physics and each departure from it.

    python benchmarks/stacking_policies.py [--episodes 100] [--observation state]

Episode i of every policy and physics starts from `reset(seed=i)`, so all see the same cylinders and
the same 20 shapes (drawn from all 810). Prints the mean final tower height (the env's score) with
the 95% interval of the mean (`actgen.policy.evaluate.summarise`), the physics steps per agent step
(the reset's settle included) and the wall time, per physics and policy:

- original: the defaults (rolling friction 0.25, the floor plane and walls, 300 steps a drop);
- rolling 0.005, table, adaptive settle: one departure each (`PhysicsConfig`, `SettleConfig`);
- previous: all three, what this env did before it followed the original.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from actgen.baseline import play_episode
from actgen.envs.stacking.config import PhysicsConfig, SettleConfig
from actgen.envs.stacking.env import StackingEnv
from actgen.baseline import RandomPlayer
from actgen.envs.stacking.policies import FlatFirstPolicy
from actgen.policy.evaluate import summarise

ADAPTIVE = SettleConfig(mode="adaptive")
VARIANTS = {
    "original": (PhysicsConfig(), SettleConfig()),
    "rolling 0.005": (PhysicsConfig(rolling_friction=0.005), SettleConfig()),
    "table": (PhysicsConfig(scene="table"), SettleConfig()),
    "adaptive settle": (PhysicsConfig(), ADAPTIVE),
    "previous": (PhysicsConfig(rolling_friction=0.005, scene="table"), ADAPTIVE),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--observation", choices=("state", "image"), default="state")
    parser.add_argument("--variants", nargs="+", choices=list(VARIANTS), default=list(VARIANTS))
    args = parser.parse_args()
    for variant in args.variants:
        physics, settle = VARIANTS[variant]
        env = StackingEnv(observation=args.observation, physics=physics, settle=settle)
        for name, policy in {"heuristic": FlatFirstPolicy(env), "random": RandomPlayer(env, seed=0)}.items():
            start = time.perf_counter()
            outcomes, steps, physics_steps = [], 0, 0
            for seed in range(args.episodes):
                outcomes.append(play_episode(env, policy, seed))
                steps += env.steps
                physics_steps += env.tower.physics_steps
            scores, returns = np.array(outcomes).T
            result = summarise(scores, returns)
            print(
                f"{variant:>15} {name:>9}: height {result.score:.3f} m (95% {result.low:.3f}-{result.high:.3f}), "
                f"median {np.median(scores):.3f}, return {result.episode_return:.3f}, {physics_steps / steps:.0f} physics steps a step "
                f"(the reset's included), {args.episodes} episodes (seeds 0-{args.episodes - 1}), {time.perf_counter() - start:.1f} s",
                flush=True,
            )
        env.close()


if __name__ == "__main__":
    main()
