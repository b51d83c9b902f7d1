"""A receiver process for tests/test_message_sizes.py: it imports only the bus session, so that
spawning it is quick."""

from __future__ import annotations

import time

from actgen.bus.session import open_session
from actgen.config import BusConfig

GREETING = b"hello"
WAIT_SECONDS = 120.0


def receive(endpoint: str, key: str, ready, results) -> None:
    """Says when the sender's greetings (b"hello") reach it, then records the sizes of the other
    messages on `key` until the sender's last one (b"last")."""
    with open_session(BusConfig(mode="client", connect=[endpoint], listen=[])) as session:
        subscriber = session.declare_subscriber(key)
        sizes, greeted = [], False
        deadline = time.monotonic() + WAIT_SECONDS
        while time.monotonic() < deadline:
            sample = subscriber.try_recv()
            if sample is None:
                time.sleep(0.005)
                continue
            payload = sample.payload.to_bytes()
            if payload == GREETING:
                if not greeted:
                    ready.put(True)
                greeted = True
                continue
            sizes.append(len(payload))
            if payload == b"last":
                break
        results.put(sizes)
