"""Subscribes to what the view shows and hands each decoded message to `actgen.record.view.RunView`."""

from __future__ import annotations

import logging
import time

from actgen.bus import schemas
from actgen.bus.node import Node
from actgen.config import RunConfig
from actgen.record.channels import CHANNELS, topic_pattern
from actgen.record.output import RerunOutput, has_display, set_aside, start_viewer
from actgen.record.view import SHOWN, RunView
from actgen.runs import RunDir
from services.observer import BATCH, ObserverLifetime, observe

log = logging.getLogger("actgen.viewer")

FLUSH_SECONDS = 1.0
"""How often the episodes the view batches are logged (the live view lags by at most this)."""


def live_viewer_url(run: RunConfig) -> str | None:
    """The viewer to stream to: the configured one, or one started here when there is a display."""
    if run.record.rerun_url:
        return run.record.rerun_url
    if run.record.spawn_viewer and has_display():
        return start_viewer(run.record.viewer_port)
    return None


class ViewerService:
    def __init__(self, node: Node, run: RunConfig, run_dir: RunDir, instance: str):
        self.node = node
        root = node.keys.root
        self.inboxes = [node.inbox(f"{root}/{topic_pattern(kind)}", CHANNELS[kind].schema, capacity=run.record.queue) for kind in SHOWN]
        self.control = node.inbox(node.keys.control, schemas.CONTROL, capacity=16)
        self.presence = node.watch_run()
        self.lifetime = ObserverLifetime(node, self.presence, run.record.linger_seconds)
        kept = set_aside(run_dir.view)
        if kept is not None:
            log.info("kept the view of the run's earlier part as %s", kept)
        self.output = RerunOutput(run_dir.view, node.keys.run_id, live_viewer_url(run))
        self.view = RunView(self.output.stream, run.record.frames_per_second)
        self.flushed_at = time.monotonic()

    def run(self) -> None:
        observe(self)

    def drain(self) -> int:
        self.presence.poll()
        if self.control.drain():
            self.lifetime.stop_on_bus()
        received = 0
        for inbox in self.inboxes:
            for key, body in inbox.drain(limit=BATCH):
                self.view.add(self.node.keys.topic_of(key), body, time.time_ns())
                received += 1
        return received

    def tick(self) -> None:
        if time.monotonic() - self.flushed_at >= FLUSH_SECONDS:
            self.view.flush()
            self.flushed_at = time.monotonic()

    def publish_metrics(self) -> None:
        received = self.view.received
        values = {f"received/{kind}": float(received[kind]) for kind in SHOWN}
        values.update(frames_shown=float(sum(self.view.frames_shown.values())), process_cpu_seconds=time.process_time())
        self.node.publish_metrics(sum(received.values()), values)

    def close(self) -> None:
        self.view.flush()
        self.output.close()
