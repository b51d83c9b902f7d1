"""CREATE's smoke preset end to end over real processes (`deploy/local.sh`, as the grid world's in
tests/test_services.py): datasets, HVAE, learner, two actors and the evaluator on a loopback bus;
results for the three splits, and episodes in which tools were really placed."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from actgen.config import load_config
from actgen.envs.create.catalog import NO_OP_ID
from actgen.envs.create.env import PLACEMENT_FEATURES
from actgen.envs.suite import get_suite
from actgen.runs import RunDir

from local_launch import RUN_TIMEOUT_SECONDS, recorded_rollouts, run_preset

SPLITS = {"train", "val", "test"}

pytestmark = pytest.mark.timeout(RUN_TIMEOUT_SECONDS + 60)


@pytest.fixture(scope="module")
def smoke(tmp_path_factory) -> Path:
    return run_preset("create", "smoke", tmp_path_factory.mktemp("create") / "create-smoke")


def test_the_smoke_run_scores_train_validation_and_test(smoke):
    results, config = RunDir(smoke).read_results(), load_config("create", "smoke")
    assert (results["env"], results["method"], results["metric"]) == ("create", "hvae-utility", "success")
    assert set(results["score"]) == SPLITS
    assert results["episodes"] == {split: config.evaluator.final_episodes for split in SPLITS}
    assert all(0.0 <= results["ci95_low"][s] <= results["score"][s] <= results["ci95_high"][s] <= 1.0 for s in SPLITS)
    assert results["env_steps"] >= config.ppo.total_env_steps


def test_the_smoke_runs_actors_placed_training_tools_that_the_state_then_named(smoke):
    config = load_config("create", "smoke")
    train = set(get_suite("create").splits(config).train.tolist())
    rollouts = recorded_rollouts(smoke)
    assert rollouts
    slots = config.create.state_tool_slots
    placed_ids, tools_chosen = [], 0
    for rollout in rollouts:
        obs = rollout.obs.reshape(-1, rollout.obs.shape[-1])
        used = obs[:, -slots * (PLACEMENT_FEATURES + 1) : -slots].reshape(len(obs), slots, PLACEMENT_FEATURES)[:, :, 0]
        ids = obs[:, -slots:]
        np.testing.assert_array_equal(used == 1.0, ids >= 0)  # a slot is used exactly where it names a tool
        placed_ids += ids[ids >= 0].astype(np.int64).tolist()
        chosen = np.take_along_axis(rollout.action_sets(), rollout.choice[..., None], -1)[..., 0]
        tools_chosen += int((chosen != NO_OP_ID).sum())
    assert tools_chosen > 0 and placed_ids, "no tool was placed"
    assert set(placed_ids) <= train and NO_OP_ID not in placed_ids
