"""A run's transport limit comes from its own largest message: what its services really send fits
under it, and a hostile message over it is dropped by the router before it reaches anyone, while
what its sender publishes next reaches every receiver (docs/reliability.md, "Large messages")."""

from __future__ import annotations

import json
import multiprocessing
import time

import numpy as np
import pytest
import zenoh

from actgen.bus import schemas
from actgen.bus.codec import encode
from actgen.bus.session import open_session, zenoh_config
from actgen.config import BusConfig, load_config
from actgen.embedding.pipeline import random_embeddings
from actgen.embedding.table import EmbeddingTable
from actgen.envs.suite import get_suite
from actgen.message_sizes import (
    HEADROOM,
    bus_for,
    embedding_dim,
    embeddings_bytes,
    largest_message_bytes,
    rollout_bytes,
    transport_limit_mib,
)
from actgen.policy.build import make_policy
from actgen.ppo.rollout import RolloutCollector
from services.launch.launcher import free_loopback_port, router_bus
from message_receiver import GREETING, receive

SMALL = ["ppo.rollout_steps=16", "actor.envs_per_actor=3", "embedding.method=random"]
RECEIVERS = 3
WAIT_SECONDS = 120.0
"""Generous: nothing here asserts how long anything took."""


def random_act(set_size: int, param_dim: int, rng: np.random.Generator):
    def act(obs: np.ndarray, action_sets: np.ndarray):
        count = len(obs)
        params = rng.uniform(-1, 1, (count, param_dim)).astype(np.float32)
        return rng.integers(0, set_size, count), params, np.zeros(count, dtype=np.float32)

    return act


@pytest.mark.parametrize("env", ["gridworld", "recommender"])
def test_a_real_rollout_and_embeddings_message_fit_the_bounds(env):
    run = load_config(env, "smoke", SMALL)
    suite = get_suite(run.env)
    spec = suite.spec(run)
    table = EmbeddingTable.build(random_embeddings(suite.num_actions, run.embedding.action_dim, 0), suite.splits(run),
                                 np.zeros(len(suite.splits(run).train), dtype=np.int64), "random")
    vector_env = suite.make_training_env(run, table, run.actor.envs_per_actor)
    collector = RolloutCollector(vector_env, run.ppo.rollout_steps, "actor-0", seed=0)
    policy = make_policy(run, spec, table.dim)
    rollout, _ = collector.collect(random_act(spec.set_size, policy.param_width, np.random.default_rng(0)), 1, table.model_id, "x")
    vector_env.close()
    assert len(encode(schemas.ROLLOUT, rollout.to_body())) <= rollout_bytes(run, spec, policy.param_width)
    wire = len(encode(schemas.EMBEDDINGS, table.to_body(env)))
    assert embeddings_bytes(suite.num_actions, embedding_dim(run)) <= wire <= embeddings_bytes(suite.num_actions, embedding_dim(run)) + 4096


def test_the_limit_is_the_runs_own_not_the_largest_schemas():
    run = load_config("gridworld", "smoke")
    largest_schema = max(schema.max_bytes for schema in schemas.ALL)
    assert largest_message_bytes(run) < largest_schema / 16
    limit = transport_limit_mib(run) * 2**20
    assert HEADROOM * largest_message_bytes(run) < limit < largest_schema / 8
    for bus in (bus_for(run), router_bus("tcp/127.0.0.1:7447", run)):
        assert json.loads(zenoh_config(bus).get_json("transport/link/rx/max_message_size")) == int(limit)
    chosen = load_config("gridworld", "smoke", ["bus.max_message_mib=300"])
    assert transport_limit_mib(chosen) == 300


def test_a_message_over_the_runs_limit_reaches_nobody_and_the_next_ones_reach_everyone():
    run = load_config("gridworld", "smoke")
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    key = "test/weights"
    hostile = int(transport_limit_mib(run) * 2**20) + 1
    context = multiprocessing.get_context("spawn")
    ready, results = context.Queue(), context.Queue()
    with open_session(router_bus(endpoint, run)):
        receivers = [context.Process(target=receive, args=(endpoint, key, ready, results)) for _ in range(RECEIVERS)]
        for receiver in receivers:
            receiver.start()
        with open_session(BusConfig(mode="client", connect=[endpoint], listen=[])) as session:
            publisher = session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK, reliability=zenoh.Reliability.RELIABLE)
            greeted, deadline = 0, time.monotonic() + WAIT_SECONDS
            while greeted < RECEIVERS and time.monotonic() < deadline:
                publisher.put(GREETING)
                time.sleep(0.05)
                while not ready.empty():
                    greeted += ready.get()
            publisher.put(bytes(hostile))
            publisher.put(b"next")
            publisher.put(b"last")
            received = [results.get(timeout=WAIT_SECONDS) for _ in receivers]
        for receiver in receivers:
            receiver.join(timeout=10)
    assert received == [[len(b"next"), len(b"last")]] * RECEIVERS
