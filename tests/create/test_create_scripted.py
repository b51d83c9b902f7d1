"""The levels are solvable as built: scripted tool sequences reach the goal in most seeded episodes.

(`benchmarks/create_scripted.py` runs 100 episodes per level and a random policy for comparison.)
"""

import numpy as np
import pytest

from actgen.envs.create.env import CreateEnv
from actgen.envs.create.scripted import SCRIPTS, all_tools_set, index_in_all_tools

EPISODES = 20
REQUIRED = 0.6
"""The issue asks for at least half of the episodes; the scripts solve 98-100 of 100 (see docs/create.md)."""


def successes(level: str, episodes: int) -> int:
    env = CreateEnv(level, action_sampler=all_tools_set(), observation="state")
    script = SCRIPTS[level]()
    solved = 0
    for seed in range(episodes):
        env.reset(seed=seed)
        script.reset()
        while True:
            spec, position = script.act(env.game)
            *_, terminated, truncated, info = env.step({"index": index_in_all_tools(spec), "position": np.asarray(position, np.float32)})
            if terminated or truncated:
                solved += int(info["score"])
                break
    return solved


@pytest.mark.parametrize("level", ["push", "navigate", "obstacle"])
def test_a_scripted_sequence_reaches_the_goal(level):
    assert successes(level, EPISODES) >= REQUIRED * EPISODES
