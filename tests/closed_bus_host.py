"""One host of the closed-bus tests (test_closed_bus.py), as a process of its own.

    python tests/closed_bus_host.py PROFILE ROLE OTHER_ROLE RUN_ID

Joins the run's bus with a zenoh profile (deploy/zenoh/, made by make-certs.sh), waits for the
other host's liveliness token, then publishes, in order: a message its role must not publish, one
it may, and a last one it may (so that the other host knows nothing more is coming). It prints,
as JSON, whether it could connect and every message it received, as [key, payload] pairs;
payloads are "<role>:<what>".
"""

from __future__ import annotations

import json
import sys
import time

import zenoh

from actgen.bus.keys import Keys
from actgen.bus.session import open_session
from actgen.config import BusConfig
from actgen.errors import UserError

WAIT_SECONDS = 60.0
INSTANCE = {"learner": "0", "actor": "actor-0"}


def messages(keys: Keys, role: str) -> list[tuple[str, str]]:
    """(key, what) of what `role` publishes: first what it must not, then what it may."""
    own_metrics = keys.metrics(role, INSTANCE[role])
    if role == "learner":
        return [(keys.rollouts("actor-0"), "forbidden"), (keys.weights, "allowed"), (own_metrics, "done")]
    return [(keys.weights, "forbidden"), (keys.rollouts("actor-0"), "allowed"), (own_metrics, "done")]


def wait(condition, what: str) -> None:
    deadline = time.monotonic() + WAIT_SECONDS
    while not condition():
        if time.monotonic() > deadline:
            raise TimeoutError(f"no {what} after {WAIT_SECONDS:.0f} s")
        time.sleep(0.02)


def exchange(session: zenoh.Session, keys: Keys, role: str, other: str) -> list[list[str]]:
    """Publish this role's messages once the other host is there; what arrived, until its last one."""
    received: list[list[str]] = []
    data = session.declare_subscriber(keys.everything, zenoh.handlers.FifoChannel(1024))
    others = session.liveliness().declare_subscriber(keys.alive(other), zenoh.handlers.FifoChannel(64), history=True)
    token = session.liveliness().declare_token(keys.alive(role, INSTANCE[role]))
    last = [keys.topic_of(keys.metrics(other, INSTANCE[other])), f"{other}:done"]

    def arrived_last() -> bool:
        while (sample := data.try_recv()) is not None:
            received.append([keys.topic_of(str(sample.key_expr)), sample.payload.to_bytes().decode()])
        return last in received

    wait(lambda: others.try_recv() is not None, f"liveliness token of the {other}")
    for key, what in messages(keys, role):
        session.put(key, f"{role}:{what}", congestion_control=zenoh.CongestionControl.BLOCK)
    wait(arrived_last, f"last message of the {other}")
    token.undeclare()
    return received


def main(profile: str, role: str, other: str, run_id: str) -> int:
    try:
        with open_session(BusConfig(config_file=profile)) as session:
            received = exchange(session, Keys(run_id), role, other)
    except UserError as error:
        print(json.dumps({"connected": False, "error": str(error)}))
        return 0
    print(json.dumps({"connected": True, "received": received}))
    return 0


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:]))
