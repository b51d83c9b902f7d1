"""The grid world's training in one process on one core, without the bus: for comparing settings.

    python benchmarks/gridworld_loop.py --run runs/x-gt --set embedding.method=ground_truth --set ppo.total_env_steps=2000000
    python benchmarks/gridworld_loop.py --run runs/x-hvae --set ppo.entropy_coef=0.1   # reuses runs/x-hvae's embeddings

The `local` preset with the `--set` overrides: the run's embeddings are built (or reused, when a
finished embedder with the same settings is in `--run`), then each actor's rollout is collected in
turn with the current weights and the learner updates on them, so every update is at lag 0 and a
seed gives the same curve on any machine. It prints the validation success every
`evaluator.every_versions` versions, then the final version's train / validation / test success
with 95% intervals, and saves the learner's checkpoint in `--run` (so that
`benchmarks/gridworld_layouts.py --run DIR --weights latest` can break its success down). It
takes a core where `deploy/local.sh` takes two, so two settings can run side by side; a curve
here matches the distributed run's only roughly (that one trains at a small, varying lag).
Figures are printed, never asserted.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

from actgen.config import load_config
from actgen.embedding.pipeline import build_embeddings
from actgen.envs.gridworld.suite import SUITE
from actgen.policy.agent import Agent
from actgen.policy.build import make_policy, policy_embeddings
from actgen.policy.evaluate import SplitEvaluator
from actgen.ppo.learner import PPOLearner
from actgen.ppo.rollout import RolloutCollector
from actgen.runs import RunDir

RECENT_EPISODES = 2000
"""Training episodes the printed training success is the mean of."""
INCARNATION = "loop"
"""The one learner start of this loop (the bus tells starts apart; here there is one)."""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--run", type=Path, required=True, help="where the embeddings are built or found")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a setting of the local preset (repeatable)")
    parser.add_argument("--seed", type=int, default=None)
    args = parser.parse_args()
    torch.set_num_threads(1)
    run = load_config("gridworld", "local", args.set, seed=args.seed)
    run_dir = RunDir(args.run).prepare(run)
    table = build_embeddings(run, SUITE, args.run, progress=False)
    embeddings = policy_embeddings(run, table)
    collectors, agents = [], []
    for index in range(run.actor.actors):
        env = SUITE.make_training_env(run, table, run.actor.envs_per_actor)
        collectors.append(RolloutCollector(env, run.ppo.rollout_steps, f"actor-{index}", run.seed * 100 + index))
        agents.append(Agent(make_policy(run, SUITE.spec(run), table.dim), embeddings, torch.device("cpu"), run.seed * 10 + index))
    learner = PPOLearner(make_policy(run, SUITE.spec(run), table.dim), torch.as_tensor(embeddings), run, torch.device("cpu"))
    evaluator = SplitEvaluator(run, table)
    scores: list[float] = []
    started = time.perf_counter()
    while not learner.finished:
        weights = learner.weights()
        for agent, collector in zip(agents, collectors):
            agent.load_weights(weights)
            rollout, episodes = collector.collect(agent.act, learner.version, table.model_id, INCARNATION)
            learner.offer(rollout)
            scores += [episode.score for episode in episodes]
        report = learner.update()
        if report.version % run.evaluator.every_versions == 0:
            validation = evaluator(learner.weights(), "val", run.evaluator.val_episodes)
            stats = report.stats
            print(f"version {report.version:5d}  {report.env_steps:>10,} steps  {report.env_steps / (time.perf_counter() - started):6,.0f} steps/s  "
                  f"train {np.mean(scores[-RECENT_EPISODES:]):.3f}  val {validation.score:.3f}  entropy {stats['entropy']:.2f}  "
                  f"kl {stats['approx_kl']:.4f}  clipped {stats['clip_fraction']:.3f}", flush=True)
    learner.save_checkpoint(run_dir.learner_checkpoint)
    for split in ("train", "val", "test"):
        result = evaluator(learner.weights(), split, run.evaluator.final_episodes)
        print(f"{split:5s} {result.score:.3f} ± {result.ci95:.3f} over {result.episodes} episodes")


if __name__ == "__main__":
    main()
