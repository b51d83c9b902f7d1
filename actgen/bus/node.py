"""A service's presence on the bus: liveliness, publishers, inboxes, latest-value servers, metrics.

This is the only way onto the bus for services and tools: nothing outside `actgen/bus/` touches
zenoh. Readers that keep payloads as they came (the recorder) or decode them on their own terms
(the fuzzer) take raw inboxes; the other services take inboxes that decode against a schema.

Subscribers and queryables get channels, never callbacks: the service's own threads make every
zenoh call (reference libraries.md B4). Every message that arrives is decoded against its schema;
rejections are counted by reason and published with the service's metrics.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any, Protocol

import zenoh

from actgen.bus import schemas
from actgen.bus.codec import Context, Rejected, RejectionCounter, Schema, decode, encode
from actgen.bus.keys import Keys

POLL_SECONDS = 0.002
"""How long a waiting loop sleeps between looks at its channels."""
REJECTIONS_EVERY_SECONDS = 1.0
"""At most this often, a waiting service publishes rejection counts that grew."""
CONTROL_CAPACITY = 16
"""Control messages kept until a service next checks for a stop (the newest, when more come)."""


class MetricsSink(Protocol):
    """Where a node also keeps the metrics it publishes (`actgen.record.metrics_table.MetricsTableWriter`)."""

    def append(self, published_at: float, step: int, service: str, instance: str, values: dict[str, float]) -> None: ...

    def close(self) -> None: ...


class Node:
    def __init__(self, session: zenoh.Session, run_id: str, service: str, instance: str, metrics_table: MetricsSink | None = None):
        """`metrics_table`, if given, gets every metrics message this node publishes (and is closed with it)."""
        self.session = session
        self.keys = Keys(run_id)
        self.service = service
        self.instance = instance
        self.rejections = RejectionCounter(f"{service}/{instance}")
        self.token = self.hold_token(service, instance)
        self._metrics = session.declare_publisher(self.keys.metrics(service, instance))
        self.metrics_table = metrics_table
        self._servers: list[LatestServer] = []
        # A ring: a flood of stops while the service is busy drops old ones instead of blocking the session.
        self._control = self.inbox(self.keys.control, schemas.CONTROL, capacity=CONTROL_CAPACITY, latest_only=True)
        self._supervisor: Liveliness | None = None
        self.stop_requested = False
        self.finish_requested = False
        self._published_rejections = 0
        self._rejections_published_at = -math.inf

    def publisher(self, key: str, reliable: bool = False) -> zenoh.Publisher:
        """A publisher; `reliable` ones block under congestion instead of dropping (rollouts, weights, results, control)."""
        if reliable:
            return self.session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK, reliability=zenoh.Reliability.RELIABLE)
        return self.session.declare_publisher(key)

    def inbox(self, key: str, schema: Schema, capacity: int = 256, latest_only: bool = False) -> Inbox:
        """Messages of `schema` on `key`, queued in a channel (a ring of `capacity` if latest_only)."""
        handler = zenoh.handlers.RingChannel(capacity) if latest_only else zenoh.handlers.FifoChannel(capacity)
        return Inbox(self, self.session.declare_subscriber(key, handler), schema)

    def raw_inbox(self, key: str, capacity: int = 256) -> RawInbox:
        """Messages on `key` as they arrived, undecoded, queued in a channel of `capacity`."""
        return RawInbox(self.session.declare_subscriber(key, zenoh.handlers.FifoChannel(capacity)))

    def serve_latest(self, key: str) -> LatestServer:
        """Answer queries on `key` with the latest payload given to `update` (late joiners)."""
        server = LatestServer(self.session.declare_queryable(key, zenoh.handlers.FifoChannel(64)))
        self._servers.append(server)
        return server

    def fetch_latest(self, key: str, schema: Schema, context: Context | None = None, timeout: float = 5.0) -> dict[str, Any] | None:
        """The latest value a queryable serves on `key`, decoded; None if none answered."""
        for reply in self.session.get(key, zenoh.handlers.FifoChannel(16), timeout=timeout):
            if reply.ok is None:
                continue
            try:
                return decode(reply.ok.payload.to_bytes(), schema, context)
            except Rejected as rejected:
                self.rejections.add(rejected, key)
        return None

    def wait_for(self, fetch: Callable[[], Any], what: str, timeout: float | None = None, retry_seconds: float = 0.5) -> Any:
        """Call `fetch` until it returns something, a stop is requested (None) or `timeout` passes."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while not self.check_stop():
            value = fetch()
            if value is not None:
                return value
            if deadline is not None and time.monotonic() > deadline:
                raise TimeoutError(f"{self.service}/{self.instance}: no {what} after {timeout} s")
            time.sleep(retry_seconds)
        return None

    def check_stop(self) -> bool:
        """Whether a stop was requested on the control key, by `request_stop`, or by the
        supervisor's staying away; a `finish` on the control key sets `finish_requested` (the
        learner ends training with the weights it has)."""
        for _, body in self._control.drain():
            if body["command"] == "finish":
                self.finish_requested = True
            else:
                self.stop_requested = True
        if self._supervisor is not None and self._supervisor_gone():
            self.stop_requested = True
        return self.stop_requested

    def stop_with(self, service: str, grace_seconds: float = 0.0) -> None:
        """Stop once every instance of `service` that was seen has been gone for `grace_seconds`:
        a service started by a launcher ends with it, even if the launcher was killed without a
        word. The grace lets a token come back that expired because a busy machine delayed its
        keep-alives (its session reconnects within seconds)."""
        self._supervisor = self.watch(service)
        self._supervisor_grace = grace_seconds
        self._supervisor_missing_since: float | None = None

    def _supervisor_gone(self) -> bool:
        if self._supervisor.poll() or not self._supervisor.departed:
            self._supervisor_missing_since = None
            return False
        now = time.monotonic()
        if self._supervisor_missing_since is None:
            self._supervisor_missing_since = now
        return now - self._supervisor_missing_since >= self._supervisor_grace

    def request_stop(self) -> None:
        self.stop_requested = True

    def publish_metrics(self, step: int, values: dict[str, float]) -> None:
        body = {"service": self.service, "instance": self.instance, "step": step, "time": time.time(),
                "values": {**values, **self.rejections.metrics()}}
        self._metrics.put(encode(schemas.METRICS, body))
        self._published_rejections = self.rejections.total()
        if self.metrics_table is not None:
            self.metrics_table.append(body["time"], step, self.service, self.instance, body["values"])

    def publish_new_rejections(self, step: int) -> None:
        """Publish the rejection counts if they grew since the last metrics (for loops that wait)."""
        now = time.monotonic()
        if self.rejections.total() != self._published_rejections and now - self._rejections_published_at >= REJECTIONS_EVERY_SECONDS:
            self._rejections_published_at = now
            self.publish_metrics(step, {})

    def watch(self, service: str) -> Liveliness:
        """The live instances of `service`, from their liveliness tokens."""
        return Liveliness(self.session, self.keys.alive(service, "*"))

    def watch_run(self) -> Liveliness:
        """Every service instance of the run that holds a liveliness token, named `service/instance`."""
        return Liveliness(self.session, self.keys.alive(), name_chunks=2)

    def hold_token(self, service: str, instance: str) -> zenoh.LivelinessToken:
        """A liveliness token that says `service/instance` is on the bus, until it is undeclared."""
        return self.session.liveliness().declare_token(self.keys.alive(service, instance))

    def close(self) -> None:
        for server in self._servers:
            server.close()
        self.token.undeclare()
        if self.metrics_table is not None:
            self.metrics_table.close()


class Inbox:
    """Decoded messages of one schema from a subscriber's channel."""

    def __init__(self, node: Node, subscriber: zenoh.Subscriber, schema: Schema):
        self.node = node
        self.subscriber = subscriber
        self.schema = schema

    def drain(self, context: Context | None = None, limit: int | None = None) -> list[tuple[str, dict[str, Any]]]:
        """Every valid message waiting now (at most `limit`), as (key, body); invalid ones are counted."""
        messages = []
        while limit is None or len(messages) < limit:
            sample = self.subscriber.try_recv()
            if sample is None:
                break
            key = str(sample.key_expr)
            try:
                if len(sample.payload) > self.schema.max_bytes:  # refused before it is copied
                    raise Rejected("oversized", f"{len(sample.payload)} bytes > {self.schema.max_bytes}")
                messages.append((key, decode(sample.payload.to_bytes(), self.schema, context)))
            except Rejected as rejected:
                self.node.rejections.add(rejected, key)
        return messages


class RawInbox:
    """Payloads from a subscriber's channel as they arrived, with their keys, for readers that keep
    them as they are or decode them on their own terms."""

    def __init__(self, subscriber: zenoh.Subscriber):
        self.subscriber = subscriber

    def arrivals(self, limit: int | None = None) -> Iterator[tuple[str, bytes]]:
        """The messages waiting now (at most `limit`), as (key, payload), taken from the channel
        one at a time as the caller reads on: a reader holds one payload at a time, not a batch."""
        taken = 0
        while limit is None or taken < limit:
            sample = self.subscriber.try_recv()
            if sample is None:
                return
            taken += 1
            yield str(sample.key_expr), sample.payload.to_bytes()

    def close(self) -> None:
        self.subscriber.undeclare()


class LatestServer:
    """A queryable answering with the latest payload, served from its own thread."""

    def __init__(self, queryable: zenoh.Queryable):
        self.queryable = queryable
        self.payload: bytes | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="latest-server", daemon=True)
        self._thread.start()

    def update(self, payload: bytes) -> None:
        self.payload = payload

    def _serve(self) -> None:
        while not self._stop.is_set():
            query = self.queryable.try_recv()
            if query is None:
                time.sleep(POLL_SECONDS)
                continue
            with query:
                if self.payload is not None:
                    query.reply(query.key_expr, self.payload)

    def close(self) -> None:
        self._stop.set()
        self._thread.join()
        self.queryable.undeclare()


class Liveliness:
    """Who holds a liveliness token under a key, updated by `poll` or `changes`. A holder is named by
    the last `name_chunks` chunks of its token's key: its instance when one service is watched,
    `service/instance` when the whole run is."""

    def __init__(self, session: zenoh.Session, key: str, name_chunks: int = 1):
        self.subscriber = session.liveliness().declare_subscriber(key, zenoh.handlers.FifoChannel(256), history=True)
        self.name_chunks = name_chunks
        self.alive: set[str] = set()
        self.departed: list[str] = []

    def changes(self) -> list[tuple[str, bool]]:
        """The tokens that came (True) or went (False) since the last look, in order, by holder."""
        changes = []
        while (sample := self.subscriber.try_recv()) is not None:
            holder = "/".join(str(sample.key_expr).split("/")[-self.name_chunks:])
            came = sample.kind == zenoh.SampleKind.PUT
            if came:
                self.alive.add(holder)
            elif holder in self.alive:
                self.alive.discard(holder)
                self.departed.append(holder)
            changes.append((holder, came))
        return changes

    def poll(self) -> set[str]:
        """The holders present now."""
        self.changes()
        return self.alive
