"""What a recording gives back: its rerun view (the viewer's code, fed from MCAP) and its policies."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from actgen.bus.codec import Rejected
from actgen.config import RunConfig
from actgen.embedding.table import EmbeddingTable
from actgen.errors import UserError
from actgen.ppo.weights import PolicyWeights
from actgen.record.output import RerunOutput
from actgen.record.reader import message_count, read_config, read_messages, read_run_id
from actgen.record.view import RunView


@dataclass(frozen=True)
class ReplayReport:
    rrd: Path
    received: Counter
    """Messages given to the view, by kind of topic."""
    rejected: Counter
    """Messages that failed validation, by reason (not logged)."""


def replay(files: list[Path], rrd: str | Path, url: str | None = None, progress: bool = True) -> ReplayReport:
    """Feed the messages of `files` through the viewer's code into `rrd` (and the viewer at `url`)."""
    config = read_config(files[0])
    output = RerunOutput(rrd, f"{read_run_id(files[0])}-replay", url)
    view = RunView(output.stream, config.record.frames_per_second)
    rejected: Counter[str] = Counter()
    try:
        for message in tqdm(read_messages(files), total=message_count(files), unit="msg", disable=not progress):
            if not view.shows(message.topic):
                continue
            try:
                body = message.body()
            except Rejected as error:
                rejected[error.reason] += 1
                continue
            view.add(message.topic, body, message.log_time)
        view.flush()
    finally:
        output.close()
    return ReplayReport(Path(rrd), view.received, rejected)


@dataclass(frozen=True)
class RecordedPolicy:
    config: RunConfig
    table: EmbeddingTable
    version: int
    tensors: dict[str, np.ndarray]


def recorded_policy(files: list[Path], version: int | None = None) -> RecordedPolicy:
    """The run's config, embeddings and the weights of `version` (default: the last) from a recording."""
    table, weights, versions = None, None, []
    for message in read_messages(files):
        if message.topic not in ("embeddings", "weights"):
            continue
        try:
            body = message.body()
        except Rejected as error:
            raise UserError(f"{message.topic} in the recording is invalid: {error}") from None
        if message.topic == "embeddings":
            table = EmbeddingTable.from_body(body)
            continue
        versions.append(body["version"])
        if version is None or body["version"] == version:
            weights = PolicyWeights.from_body(body)
    if table is None:
        raise UserError(f"no embeddings in {', '.join(map(str, files))}")
    if weights is None:
        held = f"versions {min(versions)} to {max(versions)}" if versions else "no weights"
        raise UserError(f"no weights version {version} in the recording (it holds {held})")
    if weights.model_id != table.model_id:
        raise UserError(f"weights version {weights.version} belong to embeddings {weights.model_id}, the recording's are {table.model_id}")
    tensors = {name: np.array(tensor) for name, tensor in weights.tensors.items()}
    return RecordedPolicy(read_config(files[0]), table, weights.version, tensors)
