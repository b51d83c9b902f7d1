"""The bus on real zenoh sessions over loopback: the default session config, late joiners served by
the queryables, liveliness tokens that come and go with nodes (one service's or the whole run's), inboxes
that count what they reject, raw inboxes that keep payloads as they came, the control key, and the key
expressions."""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from typing import Any

import numpy as np
import pytest
import zenoh

from actgen.bus import schemas
from actgen.bus.codec import Context, encode
from actgen.bus.keys import Keys
from actgen.bus.node import Node
from actgen.bus.session import ENVELOPE_BYTES, effective_settings, open_session, zenoh_config
from actgen.config import BusConfig
from actgen.errors import UserError
from actgen.ppo.weights import PolicyWeights
from actgen.runs import RunDir
import rl_helpers
from rl_helpers import LEARNER_START, ground_truth_table, policy_for, policy_tensors, smoke_config
from services.common import LearnerWeights, fetch_embeddings
from services.launch.launcher import free_loopback_port

RUN_ID = "bus-test"
PATIENCE_SECONDS = 20.0
"""How long a test waits for something the bus should deliver (a deadline, not a timing check)."""


def eventually(probe: Callable[[], Any], what: str) -> Any:
    return rl_helpers.eventually(probe, what, PATIENCE_SECONDS)


@pytest.fixture(scope="module")
def endpoint() -> Iterator[str]:
    """A router on loopback, as the launcher runs one, that the test's sessions connect to."""
    address = f"tcp/127.0.0.1:{free_loopback_port()}"
    with open_session(BusConfig(mode="router", listen=[address])):
        yield address


@contextmanager
def node(endpoint: str, service: str, instance: str = "0") -> Iterator[Node]:
    """A node on a session of its own (as each service process has), closed at the end."""
    with open_session(BusConfig(connect=[endpoint])) as session:
        created = Node(session, RUN_ID, service, instance)
        try:
            yield created
        finally:
            created.close()


@pytest.fixture(scope="module")
def run():
    return smoke_config()


@pytest.fixture(scope="module")
def table(run):
    return ground_truth_table(run)


def test_default_sessions_listen_on_loopback_only_and_do_not_scout_by_multicast():
    assert effective_settings(zenoh_config(BusConfig())) == {
        "mode": "peer", "listen": ["tcp/127.0.0.1:0"], "connect": [], "multicast_scouting": False,
    }


def test_a_session_links_to_the_router_over_loopback(endpoint):
    with open_session(BusConfig(connect=[endpoint])) as session:
        links = eventually(lambda: list(session.info.links()), "a link to the router")
        assert all(link.interfaces == ["lo"] for link in links)
        assert all(str(link.src).startswith("tcp/127.0.0.1:") and str(link.dst) == endpoint for link in links)


def test_an_unreadable_zenoh_config_file_is_a_user_error(tmp_path):
    bad = tmp_path / "zenoh.json5"
    bad.write_text("{ mode: ")
    with pytest.raises(UserError, match="cannot load zenoh config"):
        zenoh_config(BusConfig(config_file=str(bad)))


def test_a_late_joiner_gets_the_embeddings_from_the_queryable(endpoint, table):
    with node(endpoint, "embedder") as embedder:
        payload = encode(schemas.EMBEDDINGS, table.to_body("gridworld"))
        embedder.serve_latest(embedder.keys.embeddings).update(payload)
        embedder.publisher(embedder.keys.embeddings, reliable=True).put(payload)  # before anyone listens
        with node(endpoint, "actor", "actor-late") as late:
            fetched = fetch_embeddings(late, num_actions=len(table.ids))
    assert fetched.model_id == table.model_id and fetched.method == "ground_truth"
    np.testing.assert_array_equal(fetched.vectors, table.vectors)
    np.testing.assert_array_equal(fetched.cluster, table.cluster)
    np.testing.assert_array_equal(fetched.splits.test, table.splits.test)


def test_a_late_joiner_gets_the_latest_weights_and_then_the_newer_ones(endpoint, run, table):
    tensors = policy_tensors(policy_for(run, table))

    def weights(version: int) -> bytes:
        scaled = {name: array + version for name, array in tensors.items()}
        return encode(schemas.WEIGHTS, PolicyWeights(LEARNER_START, version, table.model_id, 256 * version, False, time.time(), scaled).to_body())

    with node(endpoint, "learner") as learner:
        publisher = learner.publisher(learner.keys.weights, reliable=True)
        server = learner.serve_latest(learner.keys.weights)
        for version in range(3):
            server.update(weights(version))
            publisher.put(weights(version))
        with node(endpoint, "actor", "actor-late") as late:
            follower = LearnerWeights(late, table.model_id, tensors)
            inbox = late.inbox(late.keys.weights, schemas.WEIGHTS, latest_only=True, capacity=2)
            # as the actor does: a session just opened may not know the queryable yet, so ask again
            latest = late.wait_for(follower.fetch, "weights", timeout=PATIENCE_SECONDS, retry_seconds=0.05)
            assert follower.incarnation == LEARNER_START and latest.version == 2 and latest.env_steps == 512
            name = next(iter(tensors))
            np.testing.assert_array_equal(latest.tensors[name], tensors[name] + 2)

            server.update(weights(3))
            eventually(lambda: publisher.matching_status.matching, "the late joiner's subscription at the learner")
            publisher.put(weights(3))
            newer = eventually(lambda: follower.published(inbox), "the next weights")
            assert [weights.version for weights in newer] == [3]


def test_a_query_with_no_server_gives_none(endpoint):
    with node(endpoint, "actor", "lonely") as lonely:
        assert lonely.fetch_latest(lonely.keys.embeddings, schemas.EMBEDDINGS, timeout=0.5) is None
        with pytest.raises(TimeoutError, match="no embeddings"):
            lonely.wait_for(lambda: None, "embeddings", timeout=0.2, retry_seconds=0.05)


def test_liveliness_tokens_appear_and_go_with_their_nodes(endpoint):
    with node(endpoint, "learner") as learner:
        actors = learner.watch("actor")
        with ExitStack() as stack:
            stack.enter_context(node(endpoint, "actor", "actor-0"))
            stack.enter_context(node(endpoint, "actor", "actor-1"))
            stack.enter_context(node(endpoint, "evaluator"))  # another service: not an actor
            eventually(lambda: actors.poll() == {"actor-0", "actor-1"}, "both actors' tokens")
        eventually(lambda: not actors.poll(), "the tokens' deletion")
        assert sorted(actors.departed) == ["actor-0", "actor-1"]
        with node(endpoint, "actor", "actor-0"):
            eventually(lambda: actors.poll() == {"actor-0"}, "the returning actor's token")


def test_a_watcher_that_joins_late_sees_the_nodes_already_there(endpoint):
    with node(endpoint, "actor", "actor-7"), node(endpoint, "learner") as learner:
        actors = learner.watch("actor")
        eventually(lambda: actors.poll() == {"actor-7"}, "the existing token")


def test_a_run_watch_names_every_service_instance_and_reports_each_coming_and_going(endpoint):
    with node(endpoint, "actor", "actor-2"), node(endpoint, "recorder") as recorder:
        presence = recorder.watch_run()
        seen: list[tuple[str, bool]] = []
        eventually(lambda: seen.extend(presence.changes()) or {"actor/actor-2", "recorder/0"} <= presence.alive, "the tokens already there")
        ghost = recorder.hold_token("learner", "ghost")
        eventually(lambda: seen.extend(presence.changes()) or "learner/ghost" in presence.alive, "the held token")
        ghost.undeclare()
        eventually(lambda: seen.extend(presence.changes()) or "learner/ghost" not in presence.alive, "the token's deletion")
    assert ("actor/actor-2", True) in seen and seen[-2:] == [("learner/ghost", True), ("learner/ghost", False)]
    assert presence.departed == ["learner/ghost"]


def test_a_raw_inbox_gives_every_payload_as_it_came_undecoded(endpoint):
    with node(endpoint, "recorder") as recorder, node(endpoint, "actor", "actor-0") as actor:
        inbox = recorder.raw_inbox(recorder.keys.everything, capacity=16)
        publisher = actor.publisher(actor.keys.frames("actor-0"), reliable=True)
        eventually(lambda: publisher.matching_status.matching, "the subscription at the publisher")
        payloads = [b"\x93 not an actgen message", encode(schemas.CONTROL, {"command": "stop", "reason": "test"}), b"third"]
        for payload in payloads:
            publisher.put(payload)
        received: list = []

        def take_two() -> bool:
            batch = list(inbox.arrivals(limit=2))
            assert len(batch) <= 2
            received.extend(batch)
            return len(received) == len(payloads)

        eventually(take_two, "the three payloads, two at a time")
        assert received == [(actor.keys.frames("actor-0"), payload) for payload in payloads]
        assert recorder.rejections.total() == 0
        inbox.close()


def test_the_transport_refuses_a_message_over_its_limit_and_the_next_one_arrives_within_a_second(endpoint):
    """zenoh drops a reassembled message over `bus.max_message_mib` before it is assembled; what
    the sender publishes next still arrives. By default the limit is the largest schema's."""
    assert json.loads(zenoh_config(BusConfig()).get_json("transport/link/rx/max_message_size")) == max(s.max_bytes for s in schemas.ALL) + ENVELOPE_BYTES
    limited = BusConfig(connect=[endpoint], max_message_mib=0.5)
    with open_session(limited) as session, node(endpoint, "actor", "actor-0") as actor:
        receiver = Node(session, RUN_ID, "recorder", "0")
        inbox = receiver.raw_inbox(receiver.keys.everything, capacity=16)
        publisher = actor.publisher(actor.keys.frames("actor-0"), reliable=True)
        eventually(lambda: publisher.matching_status.matching, "the subscription at the publisher")
        publisher.put(bytes(1024 * 1024))
        publisher.put(b"next")
        sent = time.monotonic()
        received: list = []
        while not received and time.monotonic() - sent < 1.0:
            received += list(inbox.arrivals())
            time.sleep(0.01)
        assert [payload for _, payload in received] == [b"next"]
        receiver.close()


def test_an_inbox_counts_and_drops_what_it_rejects_and_keeps_the_rest(endpoint):
    with node(endpoint, "learner") as learner, node(endpoint, "actor", "actor-0") as actor:
        inbox = learner.inbox(learner.keys.episodes(), schemas.EPISODE)
        metrics = learner.inbox(learner.keys.metrics("learner", "0"), schemas.METRICS)
        publisher = actor.publisher(actor.keys.episodes("actor-0"), reliable=True)
        good = {"actor": "actor-0", "version": 1, "env_index": 0, "episode_return": 1.0, "score": 1.0, "length": 9,
                "action_set": np.arange(50, dtype=np.int64)}
        eventually(lambda: publisher.matching_status.matching, "the subscription at the publisher")
        publisher.put(b"\x93 not an actgen message")
        publisher.put(encode(schemas.EPISODE, {**good, "action_set": np.array([5000])}))
        publisher.put(encode(schemas.METRICS, {"service": "x", "instance": "y", "step": 0, "time": 0.0, "values": {}}))
        publisher.put(encode(schemas.EPISODE, good))
        received: list = []
        eventually(lambda: received.extend(inbox.drain(Context(num_actions=1024))) or received, "the valid episode")
        eventually(lambda: sum(learner.rejections.counts.values()) == 3, "three rejections")
        assert [body["length"] for _, body in received] == [9]
        assert [key for key, _ in received] == [actor.keys.episodes("actor-0")]
        assert learner.rejections.counts == {"malformed": 1, "unknown_action": 1, "wrong_schema": 1}
        learner.publish_metrics(5, {"loss": 0.5})
        published = eventually(lambda: metrics.drain(), "the learner's metrics")
        assert published[0][1]["values"] == {"loss": 0.5, "rejected/malformed": 1.0, "rejected/unknown_action": 1.0, "rejected/wrong_schema": 1.0}


def test_a_stop_on_the_control_key_reaches_every_node(endpoint):
    with node(endpoint, "launcher") as launcher, node(endpoint, "actor", "actor-0") as actor, node(endpoint, "learner") as learner:
        assert not actor.check_stop() and not learner.check_stop()
        control = launcher.publisher(launcher.keys.control)
        stop = encode(schemas.CONTROL, {"command": "stop", "reason": "test"})

        def everyone_stopped() -> bool:
            control.put(stop)  # again until it arrives: subscriptions take a moment to spread
            return actor.check_stop() & learner.check_stop()

        eventually(everyone_stopped, "the stop to the actor and the learner")
        assert actor.wait_for(lambda: None, "weights") is None  # a stopped node waits for nothing


def test_a_flood_on_the_control_key_does_not_stall_a_node_that_is_busy(endpoint):
    """A node checks for a stop only between pieces of work; meanwhile a flood of stops (more than
    any channel holds) must not block its session, which still delivers everything else."""
    with node(endpoint, "launcher") as launcher, node(endpoint, "learner") as busy:
        episodes = busy.inbox(busy.keys.episodes(), schemas.EPISODE)
        control = launcher.publisher(launcher.keys.control)
        episode = launcher.publisher(launcher.keys.episodes("actor-0"))
        eventually(lambda: control.matching_status.matching and episode.matching_status.matching, "the subscriptions")
        stop = encode(schemas.CONTROL, {"command": "stop", "reason": "test"})
        for _ in range(1000):
            control.put(stop)
            launcher.check_stop()  # the launcher drains its own control channel as it goes
        episode.put(encode(schemas.EPISODE, {"actor": "actor-0", "version": 0, "env_index": 0, "episode_return": 0.0, "score": 0.0,
                                             "length": 1, "action_set": np.arange(3, dtype=np.int64)}))
        eventually(episodes.drain, "the episode after the flood")
        assert busy.check_stop()


def test_keys_live_under_the_run_and_refuse_wildcards():
    keys = Keys("gridworld-smoke-s1")
    assert keys.rollouts("actor-0") == "actgen/gridworld-smoke-s1/rollouts/actor-0"
    assert keys.alive("actor") == "actgen/gridworld-smoke-s1/alive/actor/*"
    assert keys.topic_of(keys.metrics("learner", "0")) == "metrics/learner/0"
    assert zenoh.KeyExpr(keys.rollouts()).intersects(zenoh.KeyExpr(keys.rollouts("actor-3")))
    for bad in ("a/b", "*", "**", "", "run id"):
        with pytest.raises(ValueError):
            Keys(bad)


@pytest.mark.parametrize("directory", ["runs/gridworld smoke", "runs/expérience-1", "runs/实验", "runs/a*b"])
def test_every_run_directory_gives_a_valid_run_id(directory):
    assert Keys(RunDir(directory).run_id).run_id
