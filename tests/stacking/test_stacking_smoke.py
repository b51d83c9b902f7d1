"""Stacking's smoke preset end to end over real processes (`deploy/local.sh`, as the grid world's in
tests/test_services.py): the shapes' pictures, the picture HVAE, learner, two actors and the
evaluator on a loopback bus; heights for the three splits, and towers really built of training
shapes that the state then named."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from actgen.config import load_config
from actgen.envs.stacking.env import SCENE_SLOTS, STATE_FEATURES
from actgen.envs.suite import get_suite
from actgen.runs import RunDir

from local_launch import RUN_TIMEOUT_SECONDS, recorded_rollouts, run_preset

SPLITS = {"train", "val", "test"}
RESTING_TOLERANCE = 0.05
"""Metres: a shape's centre may sink this far below the table top (contacts are soft), no further."""

pytestmark = pytest.mark.timeout(RUN_TIMEOUT_SECONDS + 60)


@pytest.fixture(scope="module")
def smoke(tmp_path_factory) -> Path:
    return run_preset("stacking", "smoke", tmp_path_factory.mktemp("stacking") / "stacking-smoke")


def recorded_observations(run_dir: Path) -> np.ndarray:
    rollouts = recorded_rollouts(run_dir)
    assert rollouts
    return np.concatenate([rollout.obs.reshape(-1, rollout.obs.shape[-1]) for rollout in rollouts])


def test_the_smoke_run_scores_heights_on_train_validation_and_test(smoke):
    results, config = RunDir(smoke).read_results(), load_config("stacking", "smoke")
    assert (results["env"], results["method"], results["metric"]) == ("stacking", "hvae-utility", "height")
    assert set(results["score"]) == SPLITS
    assert results["episodes"] == {split: config.evaluator.final_episodes for split in SPLITS}
    assert all(0.0 < results["ci95_low"][s] <= results["score"][s] <= results["ci95_high"][s] for s in SPLITS)
    assert results["env_steps"] >= config.ppo.total_env_steps


def test_the_smoke_runs_actors_built_towers_of_training_shapes_that_the_state_named(smoke):
    config = load_config("stacking", "smoke")
    drops = config.stacking.max_drops
    obs = recorded_observations(smoke)
    slots = obs[:, : (SCENE_SLOTS + drops) * STATE_FEATURES].reshape(len(obs), SCENE_SLOTS + drops, STATE_FEATURES)
    ids = obs[:, -drops:]
    dropped = slots[:, SCENE_SLOTS:, 0] == 1.0
    np.testing.assert_array_equal(dropped, ids >= 0)  # a drop slot is used exactly where it names a shape
    assert dropped.any(), "no shape was dropped"
    assert set(ids[dropped].astype(np.int64).tolist()) <= set(get_suite("stacking").splits(config).train.tolist())
    heights = slots[:, SCENE_SLOTS:, 3][dropped]
    assert heights.min() > -RESTING_TOLERANCE  # every dropped shape rests on the table or on the tower
    cylinder_tops = 2 * slots[:, :SCENE_SLOTS, 3].max(axis=1, keepdims=True)
    on_the_cylinders = slots[:, SCENE_SLOTS:, 3] > cylinder_tops
    assert (on_the_cylinders & dropped).any(), "no shape came to rest above the cylinders"
