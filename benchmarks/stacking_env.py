"""Agent steps per second of shape stacking on one core, with image and with state observations.

    python benchmarks/stacking_env.py [--episodes 20]

A random policy (uniform over the set and stop) plays seeded episodes in one process. An agent
step is a drop and its settling (plus the 84 x 84 render of image observations); the costs
inside it are printed too: a reset (building the episode's model, settling the two cylinders),
physics steps per drop, and one 84 x 84 render.
"""

from __future__ import annotations

import argparse
import time

from actgen.envs.stacking import gl
from actgen.envs.stacking.env import StackingEnv
from actgen.envs.stacking.policies import RandomPolicy

RENDERS = 200


def measure(observation: str, episodes: int) -> dict[str, float]:
    env = StackingEnv(observation=observation, render_mode="rgb_array", render_size=84)
    policy = RandomPolicy(env, seed=0)
    steps = drops = drop_physics = 0
    reset_seconds = step_seconds = 0.0
    for seed in range(episodes):
        start = time.perf_counter()
        obs, _ = env.reset(seed=seed)
        reset_seconds += time.perf_counter() - start
        after_reset = env.tower.physics_steps
        terminated = False
        while not terminated:
            start = time.perf_counter()
            obs, _, terminated, _, info = env.step(policy(obs))
            step_seconds += time.perf_counter() - start
            steps += 1
        drops += info["drops"]
        drop_physics += env.tower.physics_steps - after_reset
    start = time.perf_counter()
    for _ in range(RENDERS):
        env.render()
    render_seconds = time.perf_counter() - start
    env.close()
    return {
        "agent steps/s": steps / (reset_seconds + step_seconds),
        "reset ms": reset_seconds / episodes * 1e3,
        "step ms": step_seconds / steps * 1e3,
        "physics steps per drop": drop_physics / max(drops, 1),
        "render ms": render_seconds / RENDERS * 1e3,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=20)
    args = parser.parse_args()
    print(f"MuJoCo OpenGL backend: {gl.BACKEND}; {args.episodes} seeded random-policy episodes each, one process")
    for observation in ("state", "image"):
        figures = measure(observation, args.episodes)
        print(f"{observation:>5}: " + ", ".join(f"{name} {value:.1f}" for name, value in figures.items()))


if __name__ == "__main__":
    main()
