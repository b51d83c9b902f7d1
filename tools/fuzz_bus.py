"""Publishes hostile messages on every topic of a running actgen run, and reports what it sent.

    python tools/fuzz_bus.py --connect tcp/127.0.0.1:PORT --run-id RUN [--seed 0] [--report FILE]
                             [--messages N --rate PER_SECOND --seconds S]

It joins the run's bus like any service, takes the learner's latest weights and the embedder's
embeddings from their queryables and one actor rollout from the wire, turns each of these (and
valid bodies of the small messages) into hostile variants (`actgen.bus.fuzz`), and publishes them
reliably (congestion control BLOCK, so none is dropped on the way): every variant once, or with
`--messages`, pass after pass of fresh variants, the topics in turn, at a bounded rate. It also holds liveliness
tokens of an actor and a learner that do not exist, and drops them at the end. The report (JSON)
gives, per topic, the messages sent by kind and the rejection reasons receivers must count, and
per service what it did count (the growth of the rejection counts in its metrics, read once they
have stopped changing; a service's counts from before the fuzzer joined are taken as zero).
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import time
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from actgen.bus import schemas
from actgen.bus.codec import Rejected, Schema, decode
from actgen.bus.fuzz import HostileMessage, companion_bodies, hostile_messages
from actgen.bus.node import POLL_SECONDS, Node
from actgen.bus.session import open_session
from actgen.config import BusConfig
from actgen.errors import UserError, reports_user_errors
from actgen.fileio import atomic_write_json

GHOSTS = ("actor", "learner")
"""Services the fuzzer pretends to be an instance of, through a liveliness token."""
GHOST_INSTANCE = "fuzz-ghost"
PROGRESS_EVERY = 5000
"""Messages between two progress lines (and two reads of the services' counts)."""


def sniff_rollout(node: Node, timeout: float) -> dict:
    """The first valid rollout an actor publishes."""
    rollouts = node.raw_inbox(node.keys.rollouts(), capacity=16)
    deadline = time.monotonic() + timeout
    try:
        while time.monotonic() < deadline:
            for _, payload in rollouts.arrivals():
                try:
                    return decode(payload, schemas.ROLLOUT)
                except Rejected:
                    continue
            time.sleep(POLL_SECONDS)
    finally:
        rollouts.close()
    raise UserError(f"no rollout on {node.keys.rollouts()} within {timeout:.0f} s: is the run going?")


def targets(node: Node, timeout: float) -> dict[str, tuple[Schema, dict]]:
    """A valid body of every topic, by topic, from what the run serves and sends."""
    weights = node.wait_for(lambda: node.fetch_latest(node.keys.weights, schemas.WEIGHTS), "weights", timeout)
    embeddings = node.wait_for(lambda: node.fetch_latest(node.keys.embeddings, schemas.EMBEDDINGS), "embeddings", timeout)
    rollout = sniff_rollout(node, timeout)
    return {"weights": (schemas.WEIGHTS, weights), "embeddings": (schemas.EMBEDDINGS, embeddings),
            "rollouts/fuzzer": (schemas.ROLLOUT, rollout), **companion_bodies(rollout)}


class RejectionWatch:
    """The rejection counts each service last published in its metrics, by reason."""

    def __init__(self, node: Node):
        self.inbox = node.raw_inbox(node.keys.metrics(), capacity=65536)
        self.counts: dict[str, dict[str, int]] = {}

    def poll(self) -> dict[str, dict[str, int]]:
        for _, payload in self.inbox.arrivals():
            try:
                body = decode(payload, schemas.METRICS)
            except Rejected:  # our own hostile metrics
                continue
            counts = {key.removeprefix("rejected/"): int(value) for key, value in body["values"].items() if key.startswith("rejected/")}
            self.counts[f"{body['service']}/{body['instance']}"] = counts
        return {service: dict(counts) for service, counts in self.counts.items()}

    def settle(self, quiet_seconds: float, timeout: float) -> dict[str, dict[str, int]]:
        """The counts once none has changed for `quiet_seconds` (or `timeout` passed)."""
        deadline, last, quiet_since = time.monotonic() + timeout, self.poll(), time.monotonic()
        while time.monotonic() < deadline and time.monotonic() - quiet_since < quiet_seconds:
            time.sleep(POLL_SECONDS * 50)
            current = self.poll()
            if current != last:
                last, quiet_since = current, time.monotonic()
        return last


def counted_since(before: dict[str, dict[str, int]], after: dict[str, dict[str, int]]) -> dict[str, dict[str, int]]:
    """Rejections by service and reason that were counted between two looks."""
    grown = {}
    for service, counts in after.items():
        delta = {reason: count - before.get(service, {}).get(reason, 0) for reason, count in counts.items()}
        if any(delta.values()):
            grown[service] = {reason: count for reason, count in sorted(delta.items()) if count}
    return dict(sorted(grown.items()))


@dataclass(frozen=True)
class Budget:
    """How much to send: `messages` in all (None: every variant once), at most `rate` a second
    (None: as fast as the bus takes them), for at most `seconds` (None: no limit)."""

    messages: int | None = None
    rate: float | None = None
    seconds: float | None = None


def hostile_stream(found: dict[str, tuple[Schema, dict]], rng: np.random.Generator, oversized_limit: int | None,
                   passes: int | None = None) -> Iterator[tuple[str, HostileMessage]]:
    """(topic, message), `passes` times (None: without end) fresh random variants of every
    topic's valid body, the topics taken in turn."""
    for _ in itertools.count() if passes is None else range(passes):
        variants = {topic: hostile_messages(schema, body, rng, oversized_limit) for topic, (schema, body) in found.items()}
        for index in range(max(len(messages) for messages in variants.values())):
            for topic, messages in variants.items():
                if index < len(messages):
                    yield topic, messages[index]


def fuzz(node: Node, seed: int, timeout: float, oversized_limit: int | None, quiet_seconds: float, budget: Budget = Budget()) -> dict:
    rng = np.random.default_rng(seed)
    watch = RejectionWatch(node)
    ghosts = [node.hold_token(service, GHOST_INSTANCE) for service in GHOSTS]
    found = targets(node, timeout)
    before = watch.settle(quiet_seconds, timeout)
    stream = hostile_stream(found, rng, oversized_limit, passes=1 if budget.messages is None else None)
    publishers = {topic: node.publisher(f"{node.keys.root}/{topic}", reliable=True) for topic in found}
    sent: dict[str, Counter] = {topic: Counter() for topic in found}
    expected: dict[str, Counter] = {topic: Counter() for topic in found}
    started = time.monotonic()
    for count, (topic, message) in enumerate(stream):
        elapsed = time.monotonic() - started
        if (budget.messages is not None and count >= budget.messages) or (budget.seconds is not None and elapsed >= budget.seconds):
            break
        if budget.rate is not None and count > elapsed * budget.rate:
            time.sleep(count / budget.rate - elapsed)
        publishers[topic].put(message.payload)
        sent[topic][message.kind] += 1
        expected[topic][message.reason] += 1
        if count % PROGRESS_EVERY == 0 and count:
            watch.poll()
            print(f"fuzz_bus: {count:,} sent, {count / elapsed:.0f} a second", file=sys.stderr, flush=True)
    seconds = time.monotonic() - started
    for publisher in publishers.values():
        publisher.undeclare()
    for ghost in ghosts:
        ghost.undeclare()
    messages_sent = sum(sum(counts.values()) for counts in sent.values())
    return {
        "sent": {topic: dict(counts) for topic, counts in sent.items()},
        "expected": {topic: dict(counts) for topic, counts in expected.items()},
        "messages": messages_sent,
        "seconds": round(seconds, 2),
        "ghost_tokens": [node.keys.alive(service, GHOST_INSTANCE) for service in GHOSTS],
        "counted": counted_since(before, watch.settle(quiet_seconds, timeout)),
    }


@reports_user_errors("fuzz_bus", TimeoutError)
def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python tools/fuzz_bus.py", description="Publish hostile messages on every topic of a run.")
    parser.add_argument("--connect", action="append", default=[], metavar="ENDPOINT", help="the run's router, such as tcp/127.0.0.1:7447")
    parser.add_argument("--bus-config", metavar="FILE", help="a zenoh json5 profile instead of --connect")
    parser.add_argument("--run-id", required=True)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--timeout", type=float, default=120.0, help="seconds to wait for the run's weights, embeddings and a rollout")
    parser.add_argument("--report", type=Path, help="also write the report here")
    parser.add_argument("--quiet-seconds", type=float, default=3.0,
                        help="the services' rejection counts are read once none has changed for this long")
    parser.add_argument("--oversized-limit-mib", type=float, metavar="MIB",
                        help="send no oversized message bigger than this (weights may be 512 MiB: a test's run need not move them)")
    parser.add_argument("--messages", type=int, metavar="N", help="send N hostile messages in all, pass after pass (default: every variant once)")
    parser.add_argument("--rate", type=float, metavar="PER_SECOND", help="send at most this many a second")
    parser.add_argument("--seconds", type=float, help="stop sending after this long")
    args = parser.parse_args(argv)
    oversized_limit = None if args.oversized_limit_mib is None else int(args.oversized_limit_mib * 2**20)
    bus = BusConfig(mode="client", connect=args.connect, listen=[], config_file=args.bus_config)
    with open_session(bus) as session:
        node = Node(session, args.run_id, "fuzzer", "0")
        try:
            report = fuzz(node, args.seed, args.timeout, oversized_limit, args.quiet_seconds, Budget(args.messages, args.rate, args.seconds))
        finally:
            node.close()
    if args.report:
        atomic_write_json(args.report, report)
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
