"""The observers' loop, and how long the recorder and the viewer stay: to the very end of the run,
so that they get the last message of every other service. Shared by both.

They stop at once when asked directly (a signal, or the launcher in-process). A stop on the bus
(`control`) is meant for the services that do the work; after one, an observer keeps receiving
until every one of those has left (its liveliness token is gone) or `linger_seconds` have passed.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Protocol

from actgen.bus.node import POLL_SECONDS, Liveliness, Node

OBSERVERS = ("recorder", "viewer", "launcher")
"""Services that outlast the run's work: they are not waited for."""
METRICS_SECONDS = 2.0
"""How often an observer publishes its own metrics."""
BATCH = 256
"""Messages taken from a channel between looks at the clock (flushes, metrics, stop)."""


class ObserverLifetime:
    """Decides when an observer is done (see the module's docstring)."""

    def __init__(self, node: Node, presence: Liveliness, linger_seconds: float, clock: Callable[[], float] = time.monotonic):
        """`presence` is the run's, from `Node.watch_run` (the caller polls it)."""
        self.node = node
        self.presence = presence
        self.linger_seconds = linger_seconds
        self.clock = clock
        self.stop_seen_at: float | None = None

    def stop_on_bus(self) -> None:
        """A stop was seen on the control key."""
        if self.stop_seen_at is None:
            self.stop_seen_at = self.clock()

    def done(self) -> bool:
        if self.node.stop_requested:
            return True
        if self.stop_seen_at is None:
            return False
        return not self._workers_present() or self.clock() - self.stop_seen_at >= self.linger_seconds

    def _workers_present(self) -> bool:
        """Whether a service that is not an observer still holds its token."""
        return any(holder.split("/")[0] not in OBSERVERS for holder in self.presence.alive)


class Observer(Protocol):
    lifetime: ObserverLifetime

    def drain(self) -> int:
        """Handle what has arrived; how many messages that was."""

    def tick(self) -> None:
        """Periodic work between drains."""

    def publish_metrics(self) -> None: ...

    def close(self) -> None:
        """Finish the output (called once, however the loop ends)."""


def observe(observer: Observer) -> None:
    """An observer's loop: drain until its lifetime is over, then drain what is left and close.
    Its first metrics go out before anything else: they tell the launcher it is subscribed."""
    observer.publish_metrics()
    published_at = time.monotonic()
    try:
        while not observer.lifetime.done():
            received = observer.drain()
            observer.tick()
            if time.monotonic() - published_at >= METRICS_SECONDS:
                observer.publish_metrics()
                published_at = time.monotonic()
            if not received:
                time.sleep(POLL_SECONDS)
        while observer.drain():
            pass
    finally:
        observer.close()
