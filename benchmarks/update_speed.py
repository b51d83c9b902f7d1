"""The learner's PPO update on its own: the time of one update on a fixed batch of the grid
world's `local` preset (2 actors x 16 envs x 64 steps, ground-truth embeddings), for the plain
update (actgen/ppo/reference.py) and the one the learner runs (actgen/ppo/update.py), on 1 and
2 torch threads, then a torch.profiler table of where the learner's update spends its time.

    python benchmarks/update_speed.py                # 15 updates of each, interleaved
    python benchmarks/update_speed.py --repeats 40   # steadier figures on a busy machine

The two updates alternate, so that a machine shared with other work slows both alike; the
ratio of their medians is the figure to read. Each update starts from the same weights, a fresh
Adam and the same minibatch order. Figures are printed, never asserted.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import torch
from torch.profiler import ProfilerActivity, profile

from actgen.config import load_config
from actgen.embedding.pipeline import build_embeddings
from actgen.envs.gridworld.suite import SUITE
from actgen.policy.agent import Agent
from actgen.policy.build import make_policy, policy_embeddings
from actgen.ppo.learner import PPOLearner
from actgen.ppo.reference import PLAIN, plain_optimizer
from actgen.ppo.rollout import RolloutCollector
from actgen.ppo.update import PREPARED_ONCE, Batch, UpdatePath, make_optimizer, ppo_update

PATHS = {"plain": (PLAIN, plain_optimizer), "learner": (PREPARED_ONCE, make_optimizer)}
"""Each update's path and optimizer."""
PROFILED_OPS = 15


def fixed_batch() -> tuple[PPOLearner, Batch]:
    """The local preset's learner and one batch of its actors' first rollouts, as the learner makes it."""
    run = load_config("gridworld", "local", ["embedding.method=ground_truth"])
    with tempfile.TemporaryDirectory() as folder:
        table = build_embeddings(run, SUITE, Path(folder), progress=False)
    embeddings = policy_embeddings(run, table)
    learner = PPOLearner(make_policy(run, SUITE.spec(run), table.dim), torch.as_tensor(embeddings), run, torch.device("cpu"))
    rollouts = []
    for index in range(run.actor.actors):
        collector = RolloutCollector(SUITE.make_training_env(run, table, run.actor.envs_per_actor), run.ppo.rollout_steps, f"actor-{index}", index)
        agent = Agent(make_policy(run, SUITE.spec(run), table.dim), embeddings, torch.device("cpu"), index)
        rollouts.append(collector.collect(agent.act, 0, table.model_id, "benchmark")[0])
    return learner, learner._batch(rollouts)


def timed_update(learner: PPOLearner, batch: Batch, path: UpdatePath, make_optimizer: Callable) -> float:
    """Seconds of one update from the learner's weights, on a copy of the policy, with the optimizer `make_optimizer` builds."""
    policy = copy.deepcopy(learner.policy)
    optimizer = make_optimizer(policy, learner.config)
    started = time.perf_counter()
    ppo_update(policy, learner.embeddings, optimizer, dataclasses.replace(batch), learner.config,
               learner.run.policy.param_entropy_coef, torch.Generator().manual_seed(0), path)
    return time.perf_counter() - started


def compare(learner: PPOLearner, batch: Batch, threads: int, repeats: int) -> None:
    torch.set_num_threads(threads)
    seconds: dict[str, list[float]] = {name: [] for name in PATHS}
    for _ in range(repeats):
        for name, (path, optimizer) in PATHS.items():
            seconds[name].append(timed_update(learner, batch, path, optimizer))
    medians = {name: statistics.median(values) for name, values in seconds.items()}
    for name, median in medians.items():
        print(f"{threads} thread(s)  {name:9s}  {1000 * median:6.1f} ms an update  {1000 * median / (len(batch) / 1000):5.1f} ms per 1,000 env steps")
    print(f"{threads} thread(s)  learner / plain: {medians['learner'] / medians['plain']:.2f}")


def profile_update(learner: PPOLearner, batch: Batch) -> None:
    torch.set_num_threads(1)
    with profile(activities=[ProfilerActivity.CPU]) as profiler:
        timed_update(learner, batch, *PATHS["learner"])
    print(profiler.key_averages().table(sort_by="self_cpu_time_total", row_limit=PROFILED_OPS))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=15, help="updates of each kind per thread count")
    args = parser.parse_args()
    learner, batch = fixed_batch()
    print(f"batch: {len(batch):,} env steps, {learner.config.epochs} epochs x {learner.config.minibatches} minibatches, "
          f"sets of {batch.action_sets.shape[1]}, {learner.embeddings.shape[0]:,} actions")
    timed_update(learner, batch, *PATHS["learner"])  # warm-up
    for threads in (1, 2):
        compare(learner, batch, threads, args.repeats)
    profile_update(learner, batch)


if __name__ == "__main__":
    main()
