"""Publishes the embeddings once they are built, and answers late joiners from a queryable.
While it builds them, it publishes its progress (dataset chunks, epochs) as `stage/...` metrics
and stops between two units of work when asked to."""

from __future__ import annotations

import logging
import time

from actgen.bus import schemas
from actgen.bus.codec import encode
from actgen.bus.node import POLL_SECONDS, Node
from actgen.config import RunConfig
from actgen.embedding.pipeline import build_embeddings
from actgen.envs.suite import get_suite
from actgen.runs import RunDir
from actgen.stages import StopRequested
from services.common import StageMetrics, stoppable

log = logging.getLogger("actgen.embedder")

METRICS_EVERY_SECONDS = 2.0
"""The embedder's metrics are gauges, repeated: a single message can be dropped under congestion
(it follows the large embeddings message) and then no recorder or viewer would ever see it."""


class EmbedderService:
    def __init__(self, node: Node, run: RunConfig, run_dir: RunDir, instance: str):
        self.node, self.run_config, self.run_dir = node, run, run_dir

    def run(self) -> None:
        started = time.time()
        try:
            with stoppable(self.node, StageMetrics(self.node)):
                table = build_embeddings(self.run_config, get_suite(self.run_config.env), self.run_dir.path, progress=False)
        except StopRequested as stopped:
            log.info("%s; what was finished is kept and the next start resumes from it", stopped)
            return
        saved = self.run_dir.embeddings
        log.info("embeddings %s (model %s)", "built" if saved.stat().st_mtime >= started else f"loaded from {saved}", table.model_id)
        payload = encode(schemas.EMBEDDINGS, table.to_body(self.run_config.env))
        server = self.node.serve_latest(self.node.keys.embeddings)
        server.update(payload)
        self.node.publisher(self.node.keys.embeddings, reliable=True).put(payload)
        metrics = {"actions": float(len(table.ids)), "dim": float(table.dim)}
        published_at = -float("inf")
        while not self.node.check_stop():
            if time.monotonic() - published_at >= METRICS_EVERY_SECONDS:
                self.node.publish_metrics(0, metrics)
                published_at = time.monotonic()
            time.sleep(POLL_SECONDS * 50)
