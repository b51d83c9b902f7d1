"""CREATE's smoke preset end to end over real processes (`deploy/local.sh`, as the grid world's in
tests/test_services.py): datasets, HVAE, learner, two actors and the evaluator on a loopback bus;
results for the three splits, and episodes in which tools were really placed."""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest

from actgen.config import load_config
from actgen.envs.create.catalog import NO_OP_ID
from actgen.envs.create.env import PLACEMENT_FEATURES
from actgen.envs.suite import get_suite
from actgen.ppo.rollout import Rollout
from actgen.record.reader import read_messages, recording_files
from actgen.runs import RunDir

ROOT = Path(__file__).resolve().parents[2]
RUN_TIMEOUT_SECONDS = 900
"""A run that has not finished by then is stuck (the smoke preset takes about two minutes alone on
2 cores, several when other work shares them)."""
SPLITS = {"train", "val", "test"}

pytestmark = pytest.mark.timeout(RUN_TIMEOUT_SECONDS + 60)


@pytest.fixture(scope="module")
def smoke(tmp_path_factory) -> Path:
    run_dir = tmp_path_factory.mktemp("create") / "create-smoke"
    done = subprocess.run([str(ROOT / "deploy" / "local.sh"), "--env", "create", "--preset", "smoke", "--run", str(run_dir), "--quiet"],
                          capture_output=True, text=True, timeout=RUN_TIMEOUT_SECONDS)
    logs = "\n".join(f"--- {log.name}\n{log.read_text()[-3000:]}" for log in sorted(RunDir(run_dir).logs_dir.glob("*.log")))
    assert done.returncode == 0, f"the run failed:\n{done.stdout}\n{done.stderr}\n{logs}"
    return run_dir


def recorded_rollouts(run_dir: Path) -> list[Rollout]:
    messages = read_messages(recording_files([RunDir(run_dir).record_dir()]))
    return [Rollout.from_body(message.body()) for message in messages if message.topic.startswith("rollouts/")]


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
