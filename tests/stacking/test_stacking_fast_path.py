"""The fast engine gives the plain engine's heights: the same random drops, the same towers."""

from __future__ import annotations

import numpy as np
import pytest

from actgen.baseline import play_episode
from actgen.envs.stacking.config import SettleConfig
from actgen.envs.stacking.env import CYLINDER_IDS, StackingEnv
from actgen.baseline import RandomPlayer
from actgen.envs.stacking.shapes import NUM_SHAPES
from actgen.envs.stacking.tower import Tower

EPISODES = 6
DROPS = 8
HEIGHT_TOLERANCE = 1e-9
"""Metres. The two engines run the same floating-point operations on the dropped shapes, so their
heights agree to the bit; a tower is chaotic, so any real difference in the physics would show as
centimetres within a few drops."""


def random_tower_heights(engine: str, seed: int) -> np.ndarray:
    """Heights after each of DROPS random drops (shape and x) on the two cylinders, [DROPS + 1, slots]."""
    rng = np.random.default_rng(seed)
    cylinder = int(rng.choice(CYLINDER_IDS))
    tower = Tower([cylinder, cylinder, *rng.choice(NUM_SHAPES, DROPS, replace=False)], SettleConfig(engine=engine), 16)
    tower.place(0, -0.6)
    tower.place(1, 0.6)
    tower.settle()
    heights = [np.pad(tower.heights(), (0, DROPS))]
    for slot in range(2, 2 + DROPS):
        tower.drop(slot, float(rng.uniform(-1.0, 1.0)))
        heights.append(np.pad(tower.heights(), (0, 2 + DROPS - tower.dropped.sum())))
    return np.array(heights)


@pytest.mark.parametrize("seed", range(EPISODES))
def test_the_fast_engine_builds_the_plain_engines_towers(seed):
    np.testing.assert_allclose(random_tower_heights("fast", seed), random_tower_heights("plain", seed), rtol=0, atol=HEIGHT_TOLERANCE)


def test_whole_episodes_score_the_same_on_both_engines():
    scores = {}
    for engine in ("fast", "plain"):
        env = StackingEnv(observation="state", settle=SettleConfig(engine=engine))
        scores[engine] = [play_episode(env, RandomPlayer(env, seed=seed), seed) for seed in range(3)]
    np.testing.assert_allclose(scores["fast"], scores["plain"], rtol=0, atol=HEIGHT_TOLERANCE)
    assert max(score for score, _ in scores["fast"]) > 0.5, "towers were built, not only the cylinders"
