"""How close the learner comes to what this CPU can do, and where a training second goes, for the
grid world's `local` preset (the same fixed batch as benchmarks/update_speed.py).

Printed, all measured in this one run:
- the FLOPs of one PPO update (matrix products and convolutions, counted by torch from the
  model's shapes), per env step;
- the FLOP/s the machine attains on the same kind of operation: the update's largest matrix
  products (the state encoders' first layers over the one-hot grid, forward and weight gradient)
  at the minibatch's size, and a large square product (the BLAS's best case);
- the fraction of those the update reaches;
- the shares of one env step's cost in a training loop: stepping the envs, the actors' inference,
  the learner's update.

    python benchmarks/learner_ceiling.py
    python benchmarks/learner_ceiling.py --threads 2 --repeats 9
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
from torch.utils.flop_counter import FlopCounterMode
from update_speed import fixed_batch, timed_update

from actgen.embedding.pipeline import build_embeddings
from actgen.embedding.table import EmbeddingTable
from actgen.envs.gridworld.suite import SUITE
from actgen.policy.agent import Agent
from actgen.policy.build import make_policy, policy_embeddings
from actgen.ppo.update import PREPARED_ONCE, make_optimizer

SQUARE = 1024
"""Side of the square product that shows the BLAS's best case."""
ENV_STEPS = 2_000
"""Steps of the vector env (and of inference) timed for the shares."""


def median_seconds(work: Callable[[], object], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        work()
        times.append(time.perf_counter() - started)
    return statistics.median(times)


def matmul_flops_per_second(rows: int, inner: int, columns: int, repeats: int) -> float:
    """FLOP/s of [rows, inner] @ [inner, columns] in float32."""
    left, right = torch.randn(rows, inner), torch.randn(inner, columns)
    torch.mm(left, right)
    return 2.0 * rows * inner * columns / median_seconds(lambda: torch.mm(left, right), repeats)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=1, help="torch threads (the learner's default is 1)")
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    learner, batch = fixed_batch()
    steps = len(batch)
    with FlopCounterMode(display=False) as counter:
        timed_update(learner, batch, PREPARED_ONCE, make_optimizer)
    flops = counter.get_total_flops()
    update = median_seconds(lambda: timed_update(learner, batch, PREPARED_ONCE, make_optimizer), args.repeats)

    run = learner.run
    minibatch = steps // run.ppo.minibatches
    features = learner.policy.actor_body.net[0].in_features
    hidden = run.policy.hidden_dim
    first_layer = statistics.mean([matmul_flops_per_second(minibatch, features, hidden, args.repeats),
                                   matmul_flops_per_second(features, minibatch, hidden, args.repeats)])
    square = matmul_flops_per_second(SQUARE, SQUARE, SQUARE, args.repeats)

    table = learner_table(run)
    env = SUITE.make_training_env(run, table, run.actor.envs_per_actor)
    agent = Agent(make_policy(run, SUITE.spec(run), table.dim), policy_embeddings(run, table), torch.device("cpu"), 0)
    obs = env.reset(0)
    rng = np.random.default_rng(0)
    loops = ENV_STEPS // env.num_envs
    env_seconds = median_seconds(lambda: [env.step(rng.integers(0, env.set_size, env.num_envs)) for _ in range(loops)], 3) / (loops * env.num_envs)
    act_seconds = median_seconds(lambda: [agent.act(obs, env.action_sets) for _ in range(loops)], 3) / (loops * env.num_envs)
    update_seconds = update / steps

    print(f"grid world local preset, {steps:,} env steps an update ({run.ppo.epochs} epochs x {run.ppo.minibatches} minibatches), {args.threads} torch thread(s)")
    print(f"  update: {1000 * update:.0f} ms, {flops / 1e9:.2f} GFLOP ({flops / steps / 1e6:.1f} MFLOP per env step), {flops / update / 1e9:.2f} GFLOP/s")
    print(f"  attainable: the first layers' products [{minibatch} x {features}] x [{features} x {hidden}] {first_layer / 1e9:.1f} GFLOP/s, "
          f"a {SQUARE}-square product {square / 1e9:.1f} GFLOP/s")
    print(f"  the update reaches {flops / update / first_layer:.0%} of the first layers' rate and {flops / update / square:.0%} of the square product's")
    total = env_seconds + act_seconds + update_seconds
    print(f"  one env step: env {1e6 * env_seconds:.1f} us ({env_seconds / total:.0%}), inference {1e6 * act_seconds:.1f} us ({act_seconds / total:.0%}), "
          f"update {1e6 * update_seconds:.1f} us ({update_seconds / total:.0%}): at most {1 / total:,.0f} env steps/s in one sequential loop")


def learner_table(run) -> EmbeddingTable:
    """The ground-truth embeddings of the grid world that fixed_batch uses."""
    with tempfile.TemporaryDirectory() as folder:
        return build_embeddings(run, SUITE, Path(folder), progress=False)


if __name__ == "__main__":
    main()
