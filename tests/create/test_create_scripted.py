"""The levels are solvable as built: scripted tool sequences reach the goal in most seeded episodes.

(`benchmarks/create_scripted.py` runs 100 episodes per level and a random policy for comparison.)
"""

import pytest

from actgen.envs.create.scripted import SCRIPTS, play, scripted_env

EPISODES = 20
REQUIRED = 0.6
"""The issue asks for at least half of the episodes; the scripts solve 98-100 of 100 (see docs/create.md)."""


def successes(level: str, episodes: int) -> int:
    env, script = scripted_env(level, observation="state"), SCRIPTS[level]()
    return int(sum(play(env, script, seed) for seed in range(episodes)))


@pytest.mark.parametrize("level", ["push", "navigate", "obstacle"])
def test_a_scripted_sequence_reaches_the_goal(level):
    assert successes(level, EPISODES) >= REQUIRED * EPISODES
