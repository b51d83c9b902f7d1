"""A bus client of the multi-host run test (test_multi_host_run.py), as a process on a host of its own.

    python tests/multi_host_client.py observe PROFILE RUN_ID LOG
    python tests/multi_host_client.py rogue PROFILE RUN_ID LOG

observe: follows the run as any member may (the operator's certificate): appends to LOG, one JSON
line each, every liveliness token that comes or goes, every weights and embeddings message, and
every few seconds what the weights' and embeddings' queryables answer. Runs until SIGTERM.

rogue: a client with a valid actor certificate turned hostile. It waits for the learner's weights
(so it is admitted to the bus and sees the current learner start), then offers forgeries that a
service could not tell from the real ones by their content: the same learner start's weights with
a version far ahead and `final` set, and embeddings of another model. It publishes each, serves
each from a queryable, and holds the queryables up until SIGTERM. LOG gets what it did.
"""

from __future__ import annotations

import json
import signal
import sys
import threading
import time
from pathlib import Path

import zenoh

from actgen.bus import schemas
from actgen.bus.codec import Rejected, decode, encode
from actgen.bus.keys import Keys
from actgen.bus.session import open_session
from actgen.config import BusConfig

QUERY_EVERY_SECONDS = 5.0
QUERY_TIMEOUT_SECONDS = 3.0
POLL_SECONDS = 0.05
FORGED_VERSION_AHEAD = 1000
"""The forged weights' version is this far ahead of the real one: a follower that took them would show it."""
FORGED_MODEL_ID = "forged-embeddings"
PUTS = 5


class Log:
    def __init__(self, path: str):
        self.file = Path(path).open("a")

    def write(self, kind: str, **fields: object) -> None:
        self.file.write(json.dumps({"time": time.time(), "kind": kind, **fields}) + "\n")
        self.file.flush()


def summary(schema: schemas.Schema, payload: bytes) -> dict:
    """What identifies a weights or embeddings message (its tensors left out)."""
    try:
        body = decode(payload, schema)
    except Rejected as rejected:
        return {"rejected": rejected.reason}
    if schema is schemas.WEIGHTS:
        return {"incarnation": body["incarnation"], "version": body["version"], "final": body["final"], "model_id": body["model_id"]}
    return {"model_id": body["model_id"]}


def observe(session: zenoh.Session, keys: Keys, log: Log, stop: threading.Event) -> None:
    tokens = session.liveliness().declare_subscriber(keys.alive(), zenoh.handlers.FifoChannel(4096), history=True)
    followed = [(schema, session.declare_subscriber(key, zenoh.handlers.FifoChannel(1024)))
                for schema, key in ((schemas.WEIGHTS, keys.weights), (schemas.EMBEDDINGS, keys.embeddings))]
    next_query = time.monotonic()
    while not stop.is_set():
        while (token := tokens.try_recv()) is not None:
            log.write("token", key=keys.topic_of(str(token.key_expr)), event="put" if token.kind == zenoh.SampleKind.PUT else "delete")
        for schema, subscriber in followed:
            while (sample := subscriber.try_recv()) is not None:
                log.write(schema.name, **summary(schema, sample.payload.to_bytes()))
        if time.monotonic() >= next_query:
            for schema, key in ((schemas.WEIGHTS, keys.weights), (schemas.EMBEDDINGS, keys.embeddings)):
                for reply in session.get(key, zenoh.handlers.FifoChannel(16), timeout=QUERY_TIMEOUT_SECONDS):
                    if reply.ok is not None:
                        log.write(f"reply/{schema.name}", **summary(schema, reply.ok.payload.to_bytes()))
            next_query = time.monotonic() + QUERY_EVERY_SECONDS
        time.sleep(POLL_SECONDS)


def forged_weights(genuine: dict) -> bytes:
    return encode(schemas.WEIGHTS, genuine | {"version": genuine["version"] + FORGED_VERSION_AHEAD, "final": True,
                                              "published_at": time.time(),
                                              "tensors": {name: array * 0 for name, array in genuine["tensors"].items()}})


def forged_embeddings(genuine: dict) -> bytes:
    return encode(schemas.EMBEDDINGS, genuine | {"model_id": FORGED_MODEL_ID, "vectors": -genuine["vectors"]})


def rogue(session: zenoh.Session, keys: Keys, log: Log, stop: threading.Event) -> None:
    weights = session.declare_subscriber(keys.weights, zenoh.handlers.FifoChannel(64))
    genuine_weights = None
    while genuine_weights is None and not stop.is_set():
        sample = weights.try_recv()
        genuine_weights = decode(sample.payload.to_bytes(), schemas.WEIGHTS) if sample is not None else None
        time.sleep(POLL_SECONDS)
    genuine_embeddings = None
    while genuine_embeddings is None and not stop.is_set():
        replies = [reply.ok for reply in session.get(keys.embeddings, timeout=QUERY_TIMEOUT_SECONDS) if reply.ok is not None]
        genuine_embeddings = decode(replies[0].payload.to_bytes(), schemas.EMBEDDINGS) if replies else None
    if stop.is_set():
        return
    forgeries = {keys.weights: forged_weights(genuine_weights), keys.embeddings: forged_embeddings(genuine_embeddings)}
    log.write("admitted", incarnation=genuine_weights["incarnation"], version=genuine_weights["version"],
              model_id=genuine_embeddings["model_id"])
    servers = {key: session.declare_queryable(key, zenoh.handlers.FifoChannel(64)) for key in forgeries}
    publishers = {key: session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK) for key in forgeries}
    for _ in range(PUTS):
        for key, payload in forgeries.items():
            publishers[key].put(payload)
        time.sleep(0.5)
    log.write("published", forged_version=genuine_weights["version"] + FORGED_VERSION_AHEAD, forged_model_id=FORGED_MODEL_ID,
              puts_per_key=PUTS)
    answered = 0
    while not stop.is_set():
        for key, server in servers.items():
            while (query := server.try_recv()) is not None:
                query.reply(key, forgeries[key])
                answered += 1
        time.sleep(POLL_SECONDS)
    log.write("queries_answered", count=answered)


def main(mode: str, profile: str, run_id: str, log_path: str) -> int:
    stop = threading.Event()
    for signum in (signal.SIGTERM, signal.SIGINT):
        signal.signal(signum, lambda *_: stop.set())
    log = Log(log_path)
    with open_session(BusConfig(config_file=profile)) as session:
        {"observe": observe, "rogue": rogue}[mode](session, Keys(run_id), log, stop)
    return 0


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:]))
