"""The grid world's ceiling per split: the success a perfect planner reaches with the action sets
a policy is given: uniform sets (of 50 by default) from the training, validation or test actions.

    python benchmarks/gridworld_oracle.py                  # 2,000 episodes per split, seed 0
    python benchmarks/gridworld_oracle.py --episodes 10000 --set-size 50 --seed 1

Every macro-action is simulated once from every interior cell of every layout with the env's own
dynamics; a breadth-first search over the cells reachable after each macro-action then says
whether the goal can be reached in the episode's 10 macro-actions. Figures are printed, never
asserted: a learned policy's success on a split is at most its ceiling here.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass

import numpy as np

from actgen.envs.gridworld import dynamics
from actgen.envs.gridworld.dynamics import NUM_ACTIONS, SIZE, GridDynamics
from actgen.splits import SPLIT_NAMES, reference_splits

CELLS = SIZE * SIZE
ENDED = -1
"""The next cell of a macro-action that ends the episode (lava or goal)."""


@dataclass(frozen=True)
class Layout:
    vertical: bool
    river: int
    opening: int


def all_layouts() -> list[Layout]:
    return [Layout(v, r, o) for v in (False, True) for r in dynamics.RIVER_INDICES for o in range(1, SIZE - 1)]


def transitions(layout: Layout) -> tuple[np.ndarray, np.ndarray]:
    """For every start cell and macro-action: the cell it ends in (ENDED if the episode ends) and
    whether it reaches the goal, int64 [CELLS, A] and bool [CELLS, A]. Cells are x * SIZE + y; the
    walls, never stood on, end everything."""
    interior = np.array([x * SIZE + y for x in range(1, SIZE - 1) for y in range(1, SIZE - 1)])
    grid = GridDynamics(len(interior) * NUM_ACTIONS)
    one = GridDynamics(1)
    one.set_layout(np.ones(1, dtype=bool), [layout.vertical], [layout.river], [layout.opening])
    grid.codes[:] = one.codes[0]
    grid.position[:] = np.stack([interior // SIZE, interior % SIZE], axis=1).repeat(NUM_ACTIONS, axis=0)
    _, terminated, _ = grid.act(np.tile(np.arange(NUM_ACTIONS), len(interior)))
    reached = grid.position[:, 0] * SIZE + grid.position[:, 1]
    reached[terminated] = ENDED
    end = np.full((CELLS, NUM_ACTIONS), ENDED, dtype=np.int64)
    goal = np.zeros((CELLS, NUM_ACTIONS), dtype=bool)
    end[interior] = reached.reshape(len(interior), NUM_ACTIONS)
    goal[interior] = grid.success.reshape(len(interior), NUM_ACTIONS)
    return end, goal


def shortest(end: np.ndarray, goal: np.ndarray, action_set: np.ndarray, macro_actions: int) -> int:
    """The fewest choices from `action_set` that reach the goal from the start (0: not within `macro_actions`)."""
    frontier = np.array([dynamics.START[0] * SIZE + dynamics.START[1]])
    seen = np.zeros(CELLS, dtype=bool)
    seen[frontier] = True
    for depth in range(1, macro_actions + 1):
        if goal[frontier][:, action_set].any():
            return depth
        following = end[frontier][:, action_set].ravel()
        following = np.unique(following[following != ENDED])
        frontier = following[~seen[following]]
        seen[frontier] = True
        if not len(frontier):
            return 0
    return 0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=2000, help="episodes per split")
    parser.add_argument("--set-size", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    started = time.perf_counter()
    layouts = all_layouts()
    tables = [transitions(layout) for layout in layouts]
    macro_actions = dynamics.DEFAULT_MAX_STEPS // dynamics.MOVES_PER_ACTION
    splits = reference_splits("grid_rnd")
    rng = np.random.default_rng(args.seed)
    print(f"{len(layouts)} layouts, sets of {args.set_size}, {args.episodes} episodes per split, seed {args.seed}")
    print(f"{'split':<6} {'actions':>7} {'ceiling':>8} {'±95%':>6} {'fewest choices (mean)':>22}")
    for name in SPLIT_NAMES:
        ids = splits.ids(name)
        depths = np.array([shortest(*tables[rng.integers(len(layouts))], rng.choice(ids, args.set_size, replace=False), macro_actions)
                           for _ in range(args.episodes)])
        rate = float(np.mean(depths > 0))
        interval = 1.96 * np.sqrt(rate * (1 - rate) / args.episodes)
        print(f"{name:<6} {len(ids):>7} {rate:>8.3f} {interval:>6.3f} {depths[depths > 0].mean():>22.2f}")
    everything = np.array([shortest(*table, np.arange(NUM_ACTIONS), macro_actions) for table in tables])
    print(f"all {NUM_ACTIONS} actions available: ceiling {np.mean(everything > 0):.3f}, fewest choices {everything[everything > 0].mean():.2f} "
          f"(over the {len(layouts)} layouts; {time.perf_counter() - started:.0f} s in all)")


if __name__ == "__main__":
    main()
