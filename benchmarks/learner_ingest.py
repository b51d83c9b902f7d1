"""How many actors one learner can feed: what the bus and the learner's checks take in, what its
PPO update consumes, and what one actor produces, for one env's preset, measured in one run.

Over loopback, a router (with the run's transport limit) and `--senders` synthetic actors, each a
process publishing one valid rollout of the preset's shape (collected by a real actor's policy)
as fast as the bus takes it, reliably as actors do. With `--across-namespaces` (root and
iproute2), the router, the receiver and each sender run in network namespaces of their own that
stand in for hosts, as in the multi-host test (tests/hosts.py): every message crosses two veth
links and a bridge, through the router's address on the bridge. One receiver process takes them in as the
learner does: its inbox and the same checks (`Context`: shapes, dtypes, set size, training
actions; versions are not checked, the copies are all of one version). Printed:
- the actor's own env steps/s (its vector env and its policy's inference, one thread);
- the rollouts/s and env steps/s the receiver took in and validated, and MiB/s on the wire, for
  each number of senders (the bus saturates where more senders add nothing);
- the PPO update's env steps/s on batches of those rollouts (the preset's epochs and minibatches);
- how many such actors one learner feeds: the smaller of the two rates over the actor's.

    python benchmarks/learner_ingest.py --env gridworld
    python benchmarks/learner_ingest.py --env recommender --senders 1 2 4 --seconds 8
    python benchmarks/learner_ingest.py --env create --set create.observation=state
    python benchmarks/learner_ingest.py --env gridworld --across-namespaces
"""

from __future__ import annotations

import argparse
import ctypes
import multiprocessing
import sys
import time
from contextlib import ExitStack
from pathlib import Path

import numpy as np
import torch

from actgen.bus import schemas
from actgen.bus.codec import Context, encode
from actgen.bus.node import Node
from actgen.bus.session import open_session
from actgen.config import BusConfig, RunConfig, load_config
from actgen.embedding.pipeline import random_embeddings
from actgen.embedding.table import EmbeddingTable
from actgen.envs.suite import get_suite
from actgen.message_sizes import bus_for
from actgen.policy.agent import Agent
from actgen.policy.build import make_policy, policy_embeddings
from actgen.ppo.learner import PPOLearner
from actgen.ppo.rollout import Rollout, RolloutCollector
from services.launch.launcher import free_loopback_port, router_bus

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from hosts import Hosts, namespaces, netns_unavailable  # noqa: E402  (the multi-host tests' namespaces)

RUN_ID = "ingest"
SETTLE_SECONDS = 1.0
"""For the receiver's subscription to reach the router."""
ACTOR_ROLLOUTS = 3
"""Rollouts collected to time the actor."""
UPDATES = 3
"""PPO updates timed."""
CLONE_NEWNET = 0x40000000
"""setns(2)'s flag for a network namespace."""
ROUTER_PORT = 7447
USAGE_ERROR = 2


def random_table(run: RunConfig) -> EmbeddingTable:
    suite = get_suite(run.env)
    splits = suite.splits(run)
    return EmbeddingTable.build(random_embeddings(suite.num_actions, run.embedding.action_dim, run.seed), splits,
                                np.zeros(len(splits.train), dtype=np.int64), "random")


def actor_rollouts(run: RunConfig, table: EmbeddingTable, count: int) -> tuple[list[Rollout], float]:
    """`count` rollouts of a real actor (its env, its policy untrained) and its env steps/s."""
    suite = get_suite(run.env)
    env = suite.make_training_env(run, table, run.actor.envs_per_actor)
    agent = Agent(make_policy(run, suite.spec(run), table.dim), policy_embeddings(run, table), torch.device("cpu"), run.seed)
    collector = RolloutCollector(env, run.ppo.rollout_steps, "actor-0", run.seed)
    collector.collect(agent.act, 0, table.model_id, "bench")
    started = time.perf_counter()
    rollouts = [collector.collect(agent.act, 0, table.model_id, "bench")[0] for _ in range(count)]
    seconds = time.perf_counter() - started
    env.close()
    return rollouts, sum(rollout.env_steps for rollout in rollouts) / seconds


def update_steps_per_second(run: RunConfig, table: EmbeddingTable, rollouts: list[Rollout]) -> float:
    """Env steps/s of the PPO update on batches of `rollouts` (the preset's rollouts per update)."""
    suite = get_suite(run.env)
    learner = PPOLearner(make_policy(run, suite.spec(run), table.dim), torch.as_tensor(policy_embeddings(run, table)), run, torch.device("cpu"))
    batch = max(1, run.actor.actors)
    learner.pending = [rollouts[index % len(rollouts)] for index in range(batch)]
    learner.update(batch)
    seconds = 0.0
    for _ in range(UPDATES):
        learner.pending = [rollouts[index % len(rollouts)] for index in range(batch)]
        started = time.perf_counter()
        learner.update(batch)
        seconds += time.perf_counter() - started
    return UPDATES * batch * rollouts[0].env_steps / seconds


def learner_context(run: RunConfig, table: EmbeddingTable) -> Context:
    spec = get_suite(run.env).spec(run)
    allowed = np.zeros(spec.num_actions, dtype=bool)
    allowed[table.splits.train] = True
    return Context(num_actions=spec.num_actions, observation_shape=tuple(spec.observation_space.shape),
                   observation_dtype=spec.observation_space.dtype.name, rollout_shape=(run.ppo.rollout_steps, run.actor.envs_per_actor),
                   set_size=spec.set_size, allowed_actions=allowed, stop_choice=spec.head.stop_choice,
                   param_dim=make_policy(run, spec, table.dim).param_width)


def enter_namespace(name: str | None) -> None:
    """Move this process into the network namespace `name`, as `ip netns exec` does (None: stay)."""
    if name is None:
        return
    libc = ctypes.CDLL(None, use_errno=True)
    with open(f"/run/netns/{name}") as handle:
        if libc.setns(handle.fileno(), CLONE_NEWNET) != 0:
            raise OSError(ctypes.get_errno(), f"setns into network namespace {name}")


def route(bus: BusConfig, namespace: str | None, ready, done) -> None:
    enter_namespace(namespace)
    with open_session(bus):
        ready.put("router")
        done.wait()


def send(bus: BusConfig, namespace: str | None, actor: str, payload: bytes, seconds: float, ready, go, sent) -> None:
    enter_namespace(namespace)
    torch.set_num_threads(1)
    with open_session(bus) as session:
        node = Node(session, RUN_ID, "actor", actor)
        publisher = node.publisher(node.keys.rollouts(actor), reliable=True)
        ready.put(actor)
        go.wait()
        count, end = 0, time.monotonic() + seconds
        while time.monotonic() < end:
            publisher.put(payload)
            count += 1
        sent.put(count)
        node.close()


def receive(bus: BusConfig, namespace: str | None, context: Context, seconds: float, ready, go, taken) -> None:
    """Counts the rollouts decoded and validated in the `seconds` after `go`."""
    enter_namespace(namespace)
    torch.set_num_threads(1)
    with open_session(bus) as session:
        node = Node(session, RUN_ID, "learner", "0")
        inbox = node.inbox(node.keys.rollouts(), schemas.ROLLOUT, capacity=1024)
        time.sleep(SETTLE_SECONDS)  # for the subscription to reach the router
        ready.put("learner")
        go.wait()
        accepted, end = 0, time.monotonic() + seconds
        while time.monotonic() < end:
            arrived = inbox.drain(context)
            accepted += len(arrived)
            if not arrived:
                time.sleep(0.0005)
        taken.put((accepted, dict(node.rejections.counts)))
        node.close()


def ingest(run: RunConfig, payload: bytes, context: Context, senders: int, seconds: float, hosts: Hosts | None) -> tuple[int, int, dict]:
    """(rollouts sent, rollouts taken in and validated, rejections) with `senders` synthetic
    actors, over loopback or, given `hosts`, each process on a host of its own."""
    spawn = multiprocessing.get_context("spawn")
    endpoint = f"tcp/{hosts.address['router']}:{ROUTER_PORT}" if hosts else f"tcp/127.0.0.1:{free_loopback_port()}"
    client = bus_for(run).model_copy(update={"mode": "client", "connect": [endpoint], "listen": []})
    ready, sent, taken = spawn.Queue(), spawn.Queue(), spawn.Queue()
    go, done = spawn.Event(), spawn.Event()

    def host(role: str) -> str | None:
        return hosts.namespace[role] if hosts else None

    router = spawn.Process(target=route, args=(router_bus(endpoint, run), host("router"), ready, done))
    router.start()
    ready.get()
    receiver = spawn.Process(target=receive, args=(client, host("learner"), context, seconds, ready, go, taken))
    actors = [spawn.Process(target=send, args=(client, host(f"actor-{index}"), f"actor-{index}", payload, seconds, ready, go, sent))
              for index in range(senders)]
    for process in (receiver, *actors):
        process.start()
    for _ in (receiver, *actors):
        ready.get()
    go.set()
    published = sum(sent.get() for _ in actors)
    accepted, rejections = taken.get()
    done.set()
    for process in (*actors, receiver, router):
        process.join(timeout=10)
        if process.is_alive():
            process.kill()
    return published, accepted, rejections


def say(line: str) -> None:
    print(line, flush=True)


def measure_bus(run: RunConfig, payload: bytes, context: Context, steps: int, actor_rate: float, counts: list[int], seconds: float,
                hosts: Hosts | None) -> None:
    """One line for each number of senders: what the receiver took in and validated, and how many actors that feeds."""
    for senders in counts:
        published, accepted, rejections = ingest(run, payload, context, senders, seconds, hosts)
        rate = accepted / seconds
        say(f"  {senders} sender(s): {published / seconds:7.1f} rollouts/s published, {rate:7.1f} taken in and validated "
              f"({rate * steps:,.0f} env steps/s, {rate * len(payload) / 2**20:,.1f} MiB/s) -> feeds {rate * steps / actor_rate:.1f} such actors"
              + (f"; rejected {rejections}" if rejections else ""))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="gridworld")
    parser.add_argument("--preset", default="local")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a config override, as deploy/local.sh takes")
    parser.add_argument("--senders", type=int, nargs="+", default=[1, 2, 4])
    parser.add_argument("--seconds", type=float, default=6.0, help="how long each measurement of the bus lasts")
    parser.add_argument("--across-namespaces", action="store_true", help="router, receiver and senders each on a host of its own (root)")
    args = parser.parse_args()
    if args.across_namespaces and (why := netns_unavailable()):
        print(f"learner_ingest: --across-namespaces {why}", file=sys.stderr)
        sys.exit(USAGE_ERROR)
    torch.set_num_threads(1)
    run = load_config(args.env, args.preset, args.set)
    table = random_table(run)
    rollouts, actor_rate = actor_rollouts(run, table, ACTOR_ROLLOUTS)
    payload = encode(schemas.ROLLOUT, rollouts[0].to_body())
    steps = rollouts[0].env_steps
    update_rate = update_steps_per_second(run, table, rollouts)
    say(f"{args.env} / {args.preset} {' '.join(args.set)}: a rollout is {steps:,} env steps "
          f"({run.ppo.rollout_steps} x {run.actor.envs_per_actor}), {len(payload) / 2**20:.2f} MiB")
    say(f"  one actor (env + inference, 1 thread): {actor_rate:,.0f} env steps/s")
    say(f"  the PPO update (1 thread, {run.ppo.epochs} epochs): {update_rate:,.0f} env steps/s "
          f"-> feeds {update_rate / actor_rate:.1f} such actors")
    context = learner_context(run, table)
    with ExitStack() as stack:
        hosts = None
        if args.across_namespaces:
            hosts = stack.enter_context(namespaces(("router", "learner", *(f"actor-{index}" for index in range(max(args.senders))))))
            say(f"  across network namespaces: router at {hosts.address['router']}, receiver and each sender on a host of its own")
        measure_bus(run, payload, context, steps, actor_rate, args.senders, args.seconds, hosts)

if __name__ == "__main__":
    main()
