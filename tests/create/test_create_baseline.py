"""`actgen baseline --env create`: the random player and the level scripts, scored on every split
into results.json, with Wilson intervals (success rates)."""

from __future__ import annotations

import numpy as np
import pytest

from actgen.baseline import baselines, play_episode, run_baseline
from actgen.config import load_config
from actgen.envs.create.catalog import NO_OP_ID
from actgen.envs.create.suite import SUITE
from actgen.errors import UserError
from actgen.policy.evaluate import wilson_interval
from actgen.runs import RunDir

EPISODES = 5


def test_the_push_script_succeeds_on_every_split_and_its_interval_is_wilsons(tmp_path):
    run = load_config("create", "smoke", ["create.level=push"])
    results = run_baseline(run, RunDir(tmp_path / "scripted").prepare(run), "scripted", EPISODES)
    assert results["method"] == "scripted-scripted"
    assert results["interval"] == "wilson" and results["env_steps"] == 0
    for split, score in results["score"].items():
        assert score >= 0.8, f"the push script solves 98 of 100 seeds; {split}: {score}"
        low, high = wilson_interval(score, EPISODES)
        assert results["ci95_low"][split] == pytest.approx(low, abs=1e-4)
        assert results["ci95_high"][split] == pytest.approx(high, abs=1e-4)


def test_the_random_player_draws_its_sets_from_the_split_alone():
    run = load_config("create", "smoke", ["create.level=push"])
    offered = baselines("create")
    test_tools = SUITE.splits(run).test
    env = offered.make_env(run, test_tools)
    player = offered.players["random"](env, 0)
    score, _ = play_episode(env, player, seed=0)
    assert score in (0.0, 1.0)
    assert env.action_set[0] == NO_OP_ID
    assert np.isin(env.action_set[1:], test_tools).all()
    assert len(env.action_set) == run.sampling.eval_set_size
    env.close()


def test_a_level_without_a_script_is_refused_in_one_line(tmp_path):
    run = load_config("create", "smoke", ["create.level=seesaw"])
    with pytest.raises(UserError, match="no script for the seesaw level"):
        run_baseline(run, RunDir(tmp_path / "seesaw").prepare(run), "scripted", 1)
