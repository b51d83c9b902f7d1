"""What every service process does around its loop: arguments, config, session, signals, errors."""

from __future__ import annotations

import argparse
import logging
import signal
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Protocol

import numpy as np
import torch

from actgen.bus import schemas
from actgen.bus.codec import Context
from actgen.bus.node import Node
from actgen.bus.session import open_session
from actgen.config import RunConfig, load_saved_config
from actgen.embedding.table import EmbeddingTable
from actgen.errors import UserError
from actgen.runs import CONFIG_FILE, run_id_of


class Service(Protocol):
    def run(self) -> None:
        """The service's loop; returns when it is done or `node.stop_requested`."""


ServiceFactory = Callable[[Node, RunConfig, Path, str], Service]


def service_main(name: str, make: ServiceFactory, threads: Callable[[RunConfig], int], argv: list[str] | None = None) -> int:
    """Run one service as a process: `python -m services.<name> --run DIR [--instance ID] [--connect ENDPOINT]`."""
    parser = argparse.ArgumentParser(prog=f"python -m services.{name}")
    parser.add_argument("--run", required=True, type=Path, metavar="DIR", help="the run directory (holds config.json)")
    parser.add_argument("--instance", default="0", help="this instance's name (actors: actor-0, actor-1, ...)")
    parser.add_argument("--connect", action="append", default=[], metavar="ENDPOINT", help="a zenoh endpoint to connect to, such as tcp/127.0.0.1:7447")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format=f"%(asctime)s {name}/{args.instance} %(levelname)s %(message)s")
    try:
        run = load_saved_config(args.run / CONFIG_FILE)
        if args.connect:
            run.bus.connect = args.connect
        torch.set_num_threads(threads(run))
        with open_session(run.bus) as session:
            node = Node(session, run_id_of(args.run), name, args.instance)
            for signum in (signal.SIGTERM, signal.SIGINT):
                signal.signal(signum, lambda *_: node.request_stop())
            try:
                make(node, run, args.run, args.instance).run()
            finally:
                node.close()
    except UserError as error:
        print(f"actgen {name}: error: {error}", file=sys.stderr)
        return 2
    return 0


def fetch_embeddings(node: Node, num_actions: int) -> EmbeddingTable | None:
    """The run's embeddings from the embedder's queryable, waiting until it answers (None: stopped)."""
    context = Context(num_actions=num_actions)

    def fetch() -> EmbeddingTable | None:
        body = node.fetch_latest(node.keys.embeddings, schemas.EMBEDDINGS, context)
        if body is None:
            return None
        return EmbeddingTable(ids=body["ids"], vectors=body["vectors"], split=body["split"], cluster=body["cluster"],
                              method=body["method"], model_id=body["model_id"])

    return node.wait_for(fetch, "embeddings")


def weights_context(model_id: str, tensors: dict[str, np.ndarray], current_version: int | None = None) -> Context:
    """What a weights message must match: these embeddings and this policy's tensor shapes."""
    return Context(model_id=model_id, tensor_shapes={name: (tuple(array.shape), array.dtype.name) for name, array in tensors.items()},
                   current_version=current_version)
