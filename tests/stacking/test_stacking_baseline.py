"""`actgen baseline`: scripted stacking players scored on every split, into results.json as a trained run's."""

from __future__ import annotations

import json

import numpy as np
import pytest

from actgen.baseline import baselines, play_episode, run_baseline
from actgen.cli import main
from actgen.config import load_config
from actgen.envs.stacking.suite import SUITE
from actgen.errors import UserError
from actgen.policy.evaluate import SPLIT_SEED_OFFSET, Z_95
from actgen.runs import RunDir

EPISODES = 4


def test_results_hold_every_splits_mean_height_with_its_normal_interval(tmp_path):
    run = load_config("stacking", "smoke", seed=3)
    run_dir = RunDir(tmp_path / "heuristic").prepare(run)
    results = run_baseline(run, run_dir, "heuristic", EPISODES)
    assert json.loads(run_dir.results.read_text()) == results
    assert results["method"] == "scripted-heuristic" and results["metric"] == "height" and results["env_steps"] == 0
    assert results["interval"] == "normal", "heights are not success rates"
    # The test split's figures by hand, from the same seeded episodes on the test shapes.
    offered = baselines("stacking")
    env = offered.make_env(run, SUITE.splits(run).test)
    player = offered.players["heuristic"](env, 0)
    seed = run.seed * 1000 + SPLIT_SEED_OFFSET["test"]
    scores = np.array([play_episode(env, player, seed if episode == 0 else None)[0] for episode in range(EPISODES)])
    assert set(env.action_set.tolist()) <= set(SUITE.splits(run).test.tolist())
    half = Z_95 * scores.std(ddof=1) / np.sqrt(EPISODES)
    assert results["score"]["test"] == pytest.approx(scores.mean(), abs=1e-4)
    assert results["ci95"]["test"] == pytest.approx(half, abs=1e-4)
    assert results["ci95_low"]["test"] == pytest.approx(scores.mean() - half, abs=1e-4)
    assert results["episodes"] == {"train": EPISODES, "val": EPISODES, "test": EPISODES}
    assert min(results["score"].values()) > 0.3, "at least the cylinders (0.33 m) stand"


def test_the_command_line_writes_results_and_refuses_an_unknown_player(tmp_path, capsys):
    run = tmp_path / "random"
    assert main(["baseline", "--env", "stacking", "--preset", "smoke", "--policy", "random", "--run", str(run), "--episodes", "2", "--quiet"]) == 0
    assert "stacking random test:" in capsys.readouterr().out
    assert json.loads((run / "results.json").read_text())["method"] == "scripted-random"
    with pytest.raises(UserError, match="no scripted player 'oracle'"):
        run_baseline(load_config("stacking", "smoke"), RunDir(run), "oracle", 1)
