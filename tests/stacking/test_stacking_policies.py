"""The scripted policies: the flat-first heuristic builds taller towers than chance."""

from __future__ import annotations

import numpy as np

from actgen.baseline import play_episode
from actgen.envs.stacking.env import SCENE_SLOTS, StackingEnv
from actgen.baseline import RandomPlayer
from actgen.envs.stacking.policies import FLAT_TOPPED_TYPES, FlatFirstPolicy

EPISODES = 10
MARGIN = 0.5
"""Metres; over 100 episodes the two means differ by 1.4 m (benchmarks/stacking_policies.py, the original physics)."""


def test_the_flat_first_heuristic_beats_a_random_policy_by_a_margin():
    env = StackingEnv(observation="state")
    heuristic = [play_episode(env, FlatFirstPolicy(env), seed)[0] for seed in range(EPISODES)]
    chance = [play_episode(env, RandomPlayer(env, seed=0), seed)[0] for seed in range(EPISODES)]
    assert np.mean(heuristic) > np.mean(chance) + MARGIN


def test_the_heuristic_drops_only_flat_topped_shapes_and_then_stops():
    env = StackingEnv(observation="state")
    policy = FlatFirstPolicy(env)
    obs, _ = env.reset(seed=0)
    terminated = False
    while not terminated:
        chosen = policy(obs)
        obs, _, terminated, _, _ = env.step(chosen)
    dropped = [env.tower.shapes[slot].type.name for slot in np.flatnonzero(env.tower.dropped)[SCENE_SLOTS:]]
    assert dropped and set(dropped) <= FLAT_TOPPED_TYPES
