"""Subscribes to everything of the run and hands each message to the MCAP writer.

The hot path stays cheap: payload bytes go from the channel to the writer (which validates them
and stores msgpack messages as they are, JSON only for the small ones); no callbacks.
"""

from __future__ import annotations

import logging
import time

from actgen.bus.codec import Rejected
from actgen.bus.node import Node
from actgen.config import RunConfig
from actgen.record.writer import PARTIAL_SUFFIX, RunRecorder
from actgen.runs import RunDir
from services.observer import BATCH, ObserverLifetime, observe

log = logging.getLogger("actgen.recorder")


class RecorderService:
    def __init__(self, node: Node, run: RunConfig, run_dir: RunDir, instance: str):
        self.node = node
        self.inbox = node.raw_inbox(node.keys.everything, capacity=run.record.queue)
        self.presence = node.watch_run()
        self.lifetime = ObserverLifetime(node, self.presence, run.record.linger_seconds)
        # The run's config as saved, not this process's copy (which has its own bus endpoints).
        saved = run_dir.read_config()
        directory = run_dir.record_dir(instance)
        for unfinished in sorted(directory.glob("*" + PARTIAL_SUFFIX)):  # before this recorder opens its own
            log.warning("%s was left unfinished by an earlier recorder; recover it with `actgen salvage %s`", unfinished, unfinished)
        self.recorder = RunRecorder(directory, node.keys.run_id, saved.to_json(), run.record)

    def run(self) -> None:
        observe(self)

    def drain(self) -> int:
        for holder, alive in self.presence.changes():
            service, instance = holder.split("/")
            self.recorder.record_liveliness(service, instance, alive, time.time_ns())
        received = 0
        for key, payload in self.inbox.arrivals(limit=BATCH):
            received += 1
            topic = self.node.keys.topic_of(key)
            try:
                body = self.recorder.record(topic, payload, time.time_ns())
            except Rejected as rejected:
                self.node.rejections.add(rejected, key)
                continue
            if topic == "control" and body["command"] == "stop":
                self.lifetime.stop_on_bus()
        return received

    def tick(self) -> None:
        self.recorder.tick()

    def publish_metrics(self) -> None:
        recorder = self.recorder
        messages = sum(recorder.counts.values())
        self.node.publish_metrics(messages, {
            "messages": float(messages),
            "megabytes": recorder.payload_bytes / 1e6,
            "files": float(len(recorder.finished) + 1),
            "process_cpu_seconds": time.process_time(),
            **{f"recorded/{kind}": float(count) for kind, count in sorted(recorder.counts.items())},
        })

    def close(self) -> None:
        self.recorder.close()
