"""Chaos (issue 6; slow, not in CI): a distributed grid-world training of 15 minutes or more that
loses a random actor every minute (SIGKILL) and its learner once, halfway, must complete with a
test score within the seed-to-seed spread of clean runs of the same configuration.

    scripts/test.sh -m slow tests/test_chaos.py -s

The clean runs' seeds come from ACTGEN_CHAOS_SEEDS (default 1,2,3); the chaos run takes the
first. "Within the spread" means inside [lowest clean score - c, highest clean score + c], c the
largest 95% half-width of a clean run's test score (each score is itself an estimate from a
finite number of episodes). The figures (kills, restarts, rollouts dropped by reason, scores,
wall times) are printed and written to chaos-report.json in the test's directory.
"""

from __future__ import annotations

import json
import os
import signal
import time
import numpy as np
import pytest
from bus_run import RunUnderTest

from actgen.fileio import atomic_write_json

CHAOS_OVERRIDES = (
    "embedding.method=ground_truth",  # the policy's learning is what a fault could spoil
    "actor.envs_per_actor=16",
    "ppo.rollout_steps=128",
    "actor.rollouts_ahead=1",  # as the local preset when this test was sized
    "ppo.total_env_steps=4500000",  # about 16 minutes at the 4,800 env steps/s of 2 actors on 2 cores
    "ppo.lr_env_steps=4500000",
    "learner.checkpoint_every=5",
    "evaluator.every_versions=50",
    "evaluator.val_episodes=256",
    "evaluator.final_episodes=1000",
    "supervision.max_restarts=30",  # a kill a minute, on two actors: several restarts each per window
)
KILL_EVERY_SECONDS = 60.0
MIN_TRAINING_SECONDS = 15 * 60
RUN_SECONDS = 3 * 3600.0
"""The most one run may take (the machine is shared)."""
ACTORS = ("actor-0", "actor-1")


def seeds() -> list[int]:
    return [int(seed) for seed in os.environ.get("ACTGEN_CHAOS_SEEDS", "1,2,3").split(",")]


def complete(run: RunUnderTest) -> dict:
    """Wait for the run to end by itself; its results.json."""
    status = run.wait_for(lambda: run.launcher.poll() is not None and (run.launcher.returncode,), "the run's end", RUN_SECONDS)[0]
    assert status == 0, run.output()[-3000:]
    return run.run_dir.read_results()


def training_seconds(run: RunUnderTest) -> float:
    """From the learner's first update to its last, by the metrics' clocks."""
    times = [entry["time"] for entry in run.history.get(("learner", "0"), [])]
    return max(times) - min(times) if times else 0.0


def chaos(run: RunUnderTest, rng: np.random.Generator) -> dict:
    """Kill a random actor every minute and the learner once, once half the env steps are done."""
    kills = {"learner": 0, **{actor: 0 for actor in ACTORS}}
    rejected_by_start, load = [], []
    total = None
    next_kill = time.monotonic() + KILL_EVERY_SECONDS
    while run.launcher.poll() is None:
        run.collect()
        learner = run.latest("learner")
        total = total or run.run_dir.read_config().ppo.total_env_steps
        if not kills["learner"] and learner.get("env_steps", 0) >= total / 2:
            rejected_by_start.append(run.rejected("learner"))
            os.kill(run.pid("learner"), signal.SIGKILL)
            kills["learner"] += 1
        if time.monotonic() >= next_kill and learner.get("env_steps", 0) < total:
            actor = str(rng.choice(ACTORS))
            os.kill(run.pid("actor", actor), signal.SIGKILL)
            kills[actor] += 1
            next_kill += KILL_EVERY_SECONDS
            load.append(os.getloadavg()[0])
        time.sleep(0.5)
    rejected_by_start.append(run.rejected("learner"))
    return {"kills": kills, "learner_rejections_by_start": rejected_by_start, "mean_load_1min": round(float(np.mean(load or [0])), 1)}


def summary(results: dict) -> dict:
    return {"test": results["score"]["test"], "ci95": results["ci95"]["test"], "val": results["score"]["val"],
            "train": results["score"]["train"], "env_steps": results["env_steps"], "wall_s": results["wall_s"]}


@pytest.mark.slow
@pytest.mark.timeout(4 * RUN_SECONDS)
def test_training_survives_chaos_within_the_clean_spread(tmp_path):
    report = {"overrides": CHAOS_OVERRIDES, "clean": {}, "started": time.strftime("%Y-%m-%d %H:%M:%S")}
    for seed in seeds():
        clean = RunUnderTest(tmp_path / f"clean-s{seed}", (*CHAOS_OVERRIDES, f"seed={seed}"))
        try:
            report["clean"][seed] = summary(complete(clean)) | {"training_s": round(training_seconds(clean)), "load_1min_at_end": os.getloadavg()[0]}
        finally:
            clean.close()
        print(f"clean seed {seed}: {report['clean'][seed]}", flush=True)

    run = RunUnderTest(tmp_path / "chaos", (*CHAOS_OVERRIDES, f"seed={seeds()[0]}"))
    try:
        run.wait_for(lambda: run.learner_version() >= 1, "training to start")
        report["chaos"] = chaos(run, np.random.default_rng(0))
        results = complete(run)
        learner = run.latest("learner")
        report["chaos"] |= summary(results) | {
            "training_s": round(training_seconds(run)),
            "restarts": run.output().split("restarts during the run:")[-1].splitlines()[0].strip(),
            "dropped_stale": int(learner.get("dropped/stale", 0)),
            "launcher_notices": [line for line in run.output().splitlines() if "died" in line or "stopped answering" in line],
        }
    finally:
        run.close()

    clean_scores = [entry["test"] for entry in report["clean"].values()]
    margin = max(entry["ci95"] for entry in report["clean"].values())
    report["spread"] = [min(clean_scores) - margin, max(clean_scores) + margin]
    atomic_write_json(tmp_path / "chaos-report.json", report)
    print(json.dumps(report, indent=2), flush=True)
    assert report["chaos"]["training_s"] >= MIN_TRAINING_SECONDS, "raise ppo.total_env_steps: the chaos run trained too briefly"
    assert report["chaos"]["kills"]["learner"] == 1 and sum(report["chaos"]["kills"].values()) >= 15
    assert report["spread"][0] <= report["chaos"]["test"] <= report["spread"][1]
