"""Agent steps per second of shape stacking on one core, with image and with state observations.

    python benchmarks/stacking_env.py [--episodes 20]

A random policy (uniform over the set and stop) plays the same seeded episodes in one process under
each setting, so that the figures of one run compare as ratios on a shared machine:

- plain: the original's physics stepped as the original did (every physics step from Python, the
  parked shapes pinned back in place before each);
- fast: the same physics and heights, the parked shapes gravity-compensated and each 300-step
  settle in MuJoCo's own loop (the default);
- adaptive: the fast engine with the settle stopped once the dropped shapes are still (not the
  original's physics: see docs/stacking.md);
- previous: what this env did before it followed the original (adaptive settle, rolling friction
  0.005, a finite table), the "about 100 agent steps/s" of earlier figures.

An agent step is a drop and its settling (plus the 84 x 84 render of image observations); the costs
inside it are printed too: a reset (building the episode's model, settling the two cylinders),
physics steps per agent step (a stop or a repeat settles too), and one 84 x 84 render.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass

from actgen.envs.stacking import gl
from actgen.envs.stacking.config import PhysicsConfig, SettleConfig
from actgen.envs.stacking.env import StackingEnv
from actgen.baseline import RandomPlayer

RENDERS = 200
ORIGINAL = PhysicsConfig()
SETTINGS = {
    "plain": (SettleConfig(engine="plain"), ORIGINAL),
    "fast": (SettleConfig(engine="fast"), ORIGINAL),
    "adaptive": (SettleConfig(engine="fast", mode="adaptive"), ORIGINAL),
    "previous": (SettleConfig(engine="fast", mode="adaptive"), PhysicsConfig(rolling_friction=0.005, scene="table")),
}
"""`previous`: the settings this env had before it followed the original (adaptive settle, low rolling friction, a table)."""


@dataclass
class Tally:
    """Time and counts of one setting's episodes."""

    env: StackingEnv
    policy: RandomPlayer
    steps: int = 0
    step_physics: int = 0
    reset_seconds: float = 0.0
    step_seconds: float = 0.0

    def play(self, seed: int) -> None:
        env = self.env
        start = time.perf_counter()
        obs, _ = env.reset(seed=seed)
        self.reset_seconds += time.perf_counter() - start
        after_reset = env.tower.physics_steps
        terminated = False
        while not terminated:
            start = time.perf_counter()
            obs, _, terminated, _, _ = env.step(self.policy(obs))
            self.step_seconds += time.perf_counter() - start
            self.steps += 1
        self.step_physics += env.tower.physics_steps - after_reset

    def figures(self, episodes: int) -> dict[str, float]:
        start = time.perf_counter()
        for _ in range(RENDERS):
            self.env.render()
        render_seconds = time.perf_counter() - start
        return {
            "agent steps/s": self.steps / (self.reset_seconds + self.step_seconds),
            "reset ms": self.reset_seconds / episodes * 1e3,
            "step ms": self.step_seconds / self.steps * 1e3,
            "physics steps per step": self.step_physics / self.steps,
            "render ms": render_seconds / RENDERS * 1e3,
        }


def measure(observation: str, episodes: int) -> dict[str, dict[str, float]]:
    """Every setting's figures, their episodes interleaved so that a change of the machine's load hits all alike."""
    tallies = {}
    for name, (settle, physics) in SETTINGS.items():
        env = StackingEnv(observation=observation, settle=settle, physics=physics, render_mode="rgb_array", render_size=84)
        tallies[name] = Tally(env, RandomPlayer(env, seed=0))
    for seed in range(episodes):
        for tally in tallies.values():
            tally.play(seed)
    figures = {name: tally.figures(episodes) for name, tally in tallies.items()}
    for tally in tallies.values():
        tally.env.close()
    return figures


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=20)
    args = parser.parse_args()
    print(f"MuJoCo OpenGL backend: {gl.BACKEND}; {args.episodes} seeded random-policy episodes each, one process")
    for observation in ("state", "image"):
        figures = measure(observation, args.episodes)
        rates = {name: setting["agent steps/s"] for name, setting in figures.items()}
        for name, setting in figures.items():
            print(f"{observation:>5} {name:>8}: " + ", ".join(f"{key} {value:.1f}" for key, value in setting.items()), flush=True)
        print(f"{observation:>5}: fast / plain = {rates['fast'] / rates['plain']:.2f}, adaptive / plain = {rates['adaptive'] / rates['plain']:.2f}, "
              f"previous / plain = {rates['previous'] / rates['plain']:.2f}", flush=True)


if __name__ == "__main__":
    main()
