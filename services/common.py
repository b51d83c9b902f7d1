"""What every service process does around its loop: arguments, config, session, signals, errors."""

from __future__ import annotations

import argparse
import ctypes
import logging
import os
import signal
import sys
import time
from collections.abc import Callable
from contextlib import AbstractContextManager
from pathlib import Path
from typing import Protocol

import numpy as np
import torch

from actgen.bus import schemas
from actgen.bus.codec import Context
from actgen.bus.node import Inbox, Node
from actgen.bus.session import Session, open_session
from actgen.config import RunConfig
from actgen.embedding.table import EmbeddingTable
from actgen.errors import reports_user_errors
from actgen.message_sizes import bus_for
from actgen.ppo.weights import PolicyWeights
from actgen.record.metrics_table import MetricsTableWriter, table_label
from actgen.runs import RunDir
from actgen.stages import watching

LAUNCHER_PID_VARIABLE = "ACTGEN_LAUNCHER_PID"
"""Set by the launcher in the environment of each service it starts: that service ends with it."""
PR_SET_PDEATHSIG = 1
STAGE_METRICS_EVERY_SECONDS = 1.0


class Service(Protocol):
    def run(self) -> None:
        """The service's loop; returns when it is done or `node.stop_requested`."""


ServiceFactory = Callable[[Node, RunConfig, RunDir, str], Service]


def service_main(name: str, make: ServiceFactory, threads: Callable[[RunConfig], int], argv: list[str] | None = None) -> int:
    """Run one service as a process: `python -m services.<name> --run DIR [--instance ID] [--connect ENDPOINT]`."""
    parser = argparse.ArgumentParser(prog=f"python -m services.{name}")
    parser.add_argument("--run", required=True, type=Path, metavar="DIR", help="the run directory (holds config.json)")
    parser.add_argument("--instance", default="0", help="this instance's name (actors: actor-0, actor-1, ...)")
    parser.add_argument("--connect", action="append", default=[], metavar="ENDPOINT", help="a zenoh endpoint to connect to, such as tcp/127.0.0.1:7447")
    parser.add_argument("--bus-config", metavar="FILE", help="this process's zenoh json5 profile (deploy/zenoh/: its certificate, the router); replaces the run's bus settings")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format=f"%(asctime)s {name}/{args.instance} %(levelname)s %(message)s")
    return reports_user_errors(f"actgen {name}")(_serve)(name, make, threads, args)


def _serve(name: str, make: ServiceFactory, threads: Callable[[RunConfig], int], args: argparse.Namespace) -> int:
    """The service's process once its arguments are parsed: config, session, signals, loop."""
    run_dir = RunDir(args.run)
    run = run_dir.read_config()
    if args.connect:
        run.bus.connect = args.connect
    if args.bus_config:
        run.bus.config_file = args.bus_config
    torch.set_num_threads(threads(run))
    with open_session(bus_for(run)) as session:
        node = service_node(session, run_dir, name, args.instance)
        node.stop_with("launcher", run.supervision.absence_grace_seconds)
        for signum in (signal.SIGTERM, signal.SIGINT):
            signal.signal(signum, lambda *_: node.request_stop())
        if not end_with_launcher():
            node.request_stop()
        try:
            make(node, run, run_dir, args.instance).run()
        finally:
            node.close()
    return 0


def service_node(session: Session, run_dir: RunDir, service: str, instance: str) -> Node:
    """A service instance's node, which also writes the metrics it publishes to the run's table of them."""
    table = MetricsTableWriter(run_dir.metrics_table(table_label(service, instance)))
    return Node(session, run_dir.run_id, service, instance, table)


def end_with_launcher() -> bool:
    """In a process the launcher started: have the kernel send it SIGTERM when the launcher dies,
    even by SIGKILL (Linux). False if the launcher has died already."""
    launcher = os.environ.get(LAUNCHER_PID_VARIABLE)
    if launcher is None:
        return True
    if sys.platform.startswith("linux"):
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    return os.getppid() == int(launcher)


class StageMetrics:
    """Publishes how far a service got in long library work (`actgen.stages`) as its metrics
    `stage/<prefix><stage>/done` and `.../total`, at most once a second and whenever a stage
    starts or ends: the launcher relays them to its console."""

    def __init__(self, node: Node, step: int = 0, prefix: str = ""):
        self.node, self.step, self.prefix = node, step, prefix
        self._stage: str | None = None
        self._published_at = -float("inf")

    def __call__(self, stage: str, done: int, total: int) -> None:
        now = time.monotonic()
        boundary = stage != self._stage or done in (0, total)
        if not boundary and now - self._published_at < STAGE_METRICS_EVERY_SECONDS:
            return
        self._stage, self._published_at = stage, now
        name = "stage/" + (self.prefix + stage).replace(" ", "_")
        self.node.publish_metrics(self.step, {f"{name}/done": float(done), f"{name}/total": float(total)})


def stoppable(node: Node, progress: StageMetrics | None = None) -> AbstractContextManager[None]:
    """A block in which long library work stops (raising `actgen.stages.StopRequested`) once the
    node is asked to stop, and publishes its progress through `progress` if given."""
    return watching(node.check_stop, progress)


def fetch_embeddings(node: Node, num_actions: int) -> EmbeddingTable | None:
    """The run's embeddings from the embedder's queryable, waiting until it answers (None: stopped)."""
    context = Context(num_actions=num_actions)

    def fetch() -> EmbeddingTable | None:
        body = node.fetch_latest(node.keys.embeddings, schemas.EMBEDDINGS, context)
        return None if body is None else EmbeddingTable.from_body(body)

    return node.wait_for(fetch, "embeddings")


class LearnerWeights:
    """Tells the run's learner's weights from any others, across learner restarts.

    Versions count within one start of the learner (its incarnation): restarted, it resumes from
    its checkpoint under a new incarnation, possibly at an older version. A follower takes the
    incarnation of the first weights it fetches from the learner's queryable, and moves to a new
    one only after it has seen the learner's liveliness token go and come back, again from the
    queryable. Published weights of any other incarnation are rejected (`wrong_incarnation`), so a
    well-formed message with an invented incarnation can neither replace the policy nor end the
    run. One that copies the current incarnation off the bus cannot be told apart by its content:
    only the bus's access control (deploy/zenoh/) keeps strangers from publishing weights.
    """

    def __init__(self, node: Node, model_id: str, tensors: dict[str, np.ndarray]):
        self.node = node
        self.model_id = model_id
        self.tensor_shapes = {name: (tuple(array.shape), array.dtype.name) for name, array in tensors.items()}
        self.incarnation: str | None = None
        self._learner = node.watch("learner")

    def context(self, current_version: int | None = None) -> Context:
        """What a published weights message must match: these embeddings, this policy's tensor
        shapes and dtypes, the current incarnation and (if given) at least `current_version`."""
        return Context(model_id=self.model_id, tensor_shapes=self.tensor_shapes, current_version=current_version, incarnation=self.incarnation)

    def fetch(self) -> PolicyWeights | None:
        """The learner's latest weights from its queryable (None if it serves none yet); their
        incarnation becomes the current one."""
        body = self.node.fetch_latest(self.node.keys.weights, schemas.WEIGHTS, Context(model_id=self.model_id, tensor_shapes=self.tensor_shapes))
        if body is None:
            return None
        weights = PolicyWeights.from_body(body)
        self.incarnation = weights.incarnation
        self._learner.departed.clear()
        return weights

    def published(self, inbox: Inbox, current_version: int | None = None) -> list[PolicyWeights]:
        """The weights `inbox` has received that match `context(current_version)`, oldest first."""
        return [PolicyWeights.from_body(body) for _, body in inbox.drain(self.context(current_version))]

    def learner_gone(self) -> bool:
        """Whether the learner's token went away and has not come back."""
        self._learner.poll()
        return bool(self._learner.departed) and not self._learner.alive

    def learner_restarted(self) -> bool:
        """Whether the learner's token went away and came back since the last `fetch`."""
        self._learner.poll()
        return bool(self._learner.departed) and bool(self._learner.alive)
