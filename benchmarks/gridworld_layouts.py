"""Where a trained grid-world policy succeeds and fails: its success, lava deaths and truncations
on each of the 42 layouts (river orientation, river index, opening), with one split's action sets.

    python benchmarks/gridworld_layouts.py --run runs/g1                  # validation actions, best weights
    python benchmarks/gridworld_layouts.py --run runs/g1 --split test --episodes 10000

A policy that ignores where the opening is still crosses where the opening lies against a wall
(openings 1 and 7), by following the wall; the summary lines compare those layouts with the rest.
Figures are printed, never asserted.
"""

from __future__ import annotations

import argparse
from collections import Counter
from pathlib import Path

import torch

from actgen.embedding.table import EmbeddingTable
from actgen.envs.action_sets import UniformSets
from actgen.envs.gridworld import dynamics
from actgen.envs.gridworld.env import GridworldVector
from actgen.envs.gridworld.suite import SUITE
from actgen.policy.agent import Agent
from actgen.policy.build import make_policy, policy_embeddings
from actgen.ppo.learner import run_policy_weights
from actgen.runs import RunDir

OUTCOMES = ("success", "lava", "truncated")
WALL_OPENINGS = (1, dynamics.SIZE - 2)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--run", type=Path, required=True, help="a grid-world run directory with trained weights")
    parser.add_argument("--split", default="val", choices=("train", "val", "test"))
    parser.add_argument("--weights", default="best", choices=("best", "latest"))
    parser.add_argument("--episodes", type=int, default=6000)
    parser.add_argument("--envs", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    run_dir = RunDir(args.run)
    config = run_dir.read_config()
    table = EmbeddingTable.load(run_dir.embeddings)
    version, tensors = run_policy_weights(run_dir, args.weights)
    sampler = UniformSets(table.splits.ids(args.split), config.sampling.eval_set_size)
    env = SUITE.make_vector_env(config, args.envs, sampler)
    agent = Agent(make_policy(config, SUITE.spec(config), table.dim), policy_embeddings(config, table), torch.device("cpu"), args.seed,
                  deterministic=config.evaluator.deterministic)
    agent.load_weights(tensors)
    outcomes = run_episodes(agent, env, args.episodes, args.seed)
    print(f"{args.run} version {version}, {args.split} actions, {args.episodes} episodes")
    report(outcomes)


def run_episodes(agent: Agent, env: GridworldVector, episodes: int, seed: int) -> dict[tuple[str, int, int], Counter]:
    """The outcomes of `episodes` episodes, counted per layout (orientation, river index, opening)."""
    grid = env.grid
    outcomes: dict[tuple[str, int, int], Counter] = {}
    obs = env.reset(seed)
    layout = [layout_of(grid, i) for i in range(env.num_envs)]
    finished = 0
    while finished < episodes:
        choice, _, _ = agent.act(obs, env.action_sets)
        step = env.step(choice)
        for episode in step.episodes:
            i = episode.env_index
            outcome = "success" if episode.score else "truncated" if step.truncated[i] else "lava"
            outcomes.setdefault(layout[i], Counter())[outcome] += 1
            layout[i] = layout_of(grid, i)
            finished += 1
        obs = step.obs
    return outcomes


def layout_of(grid: dynamics.GridDynamics, index: int) -> tuple[str, int, int]:
    return ("vertical" if grid.vertical[index] else "horizontal", int(grid.river[index]), int(grid.opening[index]))


def report(outcomes: dict[tuple[str, int, int], Counter]) -> None:
    print(f"{'river':<12}{'index':>6}{'opening':>8}{'episodes':>10}" + "".join(f"{name:>11}" for name in OUTCOMES))
    for key in sorted(outcomes):
        counts = outcomes[key]
        total = sum(counts.values())
        print(f"{key[0]:<12}{key[1]:>6}{key[2]:>8}{total:>10}" + "".join(f"{counts[name] / total:>11.3f}" for name in OUTCOMES))
    for label, chosen in (("openings at a wall", lambda key: key[2] in WALL_OPENINGS), ("openings inside", lambda key: key[2] not in WALL_OPENINGS),
                          ("all", lambda key: True)):
        counts = sum((c for key, c in outcomes.items() if chosen(key)), Counter())
        total = sum(counts.values())
        shares = ", ".join(f"{name} {counts[name] / total:.3f}" for name in OUTCOMES)
        print(f"{label}: {total} episodes, {shares}")


if __name__ == "__main__":
    main()
