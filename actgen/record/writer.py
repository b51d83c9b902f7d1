"""A run's messages to MCAP files: one channel per topic, finished cleanly, rotated by size.

Files are `<run_id>.<index>.mcap` in the record directory, numbered on from the highest already
there (a restarted recorder never overwrites one). A file is written as `<name>.partial` and
renamed once finished, so a name without `.partial` always holds a complete, indexed file; a
`.partial` file left by a crash holds every chunk written before it (`actgen salvage`). Every chunk
goes to the operating system when it closes, by size or at least every `flush_seconds`, so a
crash of the recorder loses at most the open chunk.

Each file opens with the run's metadata (its id and its resolved config, one entry per field)
and the latest message of every latched topic, so that any one file can be read on its own.
"""

from __future__ import annotations

import json
import os
import re
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.writer import CompressionType, Writer

from actgen.bus.codec import decode, encode
from actgen.config import RecordConfig
from actgen.fileio import ensure_writable_dir
from actgen.record.channels import ALIVE, JSON, Channel, channel_of
from actgen.record.jsonform import json_schema, to_json, wire_schema

PARTIAL_SUFFIX = ".partial"
PROFILE = "actgen"
RUN_METADATA = "actgen.run"
CONFIG_METADATA = "actgen.config"
SCHEMA_KEY = "actgen_schema"
SCHEMA_VERSION_KEY = "actgen_schema_version"
COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
FILE_NAME = re.compile(r"^(?P<run>.+)\.(?P<index>\d{4,})\.mcap(\.partial)?$")


def segment_path(directory: Path, run_id: str, index: int) -> Path:
    return directory / f"{run_id}.{index:04d}.mcap"


def next_index(directory: Path, run_id: str) -> int:
    """One past the highest file index of this run in `directory` (finished or not)."""
    indices = [int(match["index"]) for path in directory.iterdir()
               if (match := FILE_NAME.match(path.name)) and match["run"] == run_id]
    return max(indices, default=-1) + 1


def flatten_config(config_json: str) -> dict[str, str]:
    """A config as MCAP metadata: one entry per field (`ppo.lr`), each value as JSON."""
    flat: dict[str, str] = {}

    def walk(prefix: str, value: Any) -> None:
        if isinstance(value, dict) and value:
            for key, item in value.items():
                walk(f"{prefix}.{key}" if prefix else key, item)
        else:
            flat[prefix] = json.dumps(value)

    walk("", json.loads(config_json))
    return flat


class WriteThrough:
    """A file that hands every write to the operating system at once, so that what the MCAP writer
    has written (whole chunks) survives a SIGKILL of the process. The writer writes rarely: once
    per chunk, per metadata record and at the start and the end."""

    def __init__(self, path: Path):
        self._file = open(path, "wb")

    def write(self, data: bytes) -> int:
        written = self._file.write(data)
        self._file.flush()
        return written

    def tell(self) -> int:
        return self._file.tell()

    def flush(self) -> None:
        self._file.flush()

    def fileno(self) -> int:
        return self._file.fileno()

    @property
    def closed(self) -> bool:
        return self._file.closed

    def close(self) -> None:
        self._file.close()


@dataclass
class StoredMessage:
    """A message as written: kept for the latched topics, to open every next file with."""

    log_time: int
    sequence: int
    data: bytes


@dataclass
class Segment:
    """One MCAP file being written."""

    path: Path
    stream: WriteThrough
    writer: Writer
    schema_ids: dict[str, int] = field(default_factory=dict)
    channel_ids: dict[str, int] = field(default_factory=dict)

    @property
    def partial(self) -> Path:
        return self.path.with_name(self.path.name + PARTIAL_SUFFIX)

    def size(self) -> int:
        return self.stream.tell()


class RunRecorder:
    """Writes the messages of one run; `record` validates each against its schema first."""

    def __init__(self, directory: str | Path, run_id: str, config_json: str, settings: RecordConfig,
                 clock: Callable[[], float] = time.monotonic):
        self.directory = ensure_writable_dir(directory)
        self.run_id = run_id
        self.metadata = flatten_config(config_json)
        self.settings = settings
        self.clock = clock
        self.finished: list[Path] = []
        self.counts: Counter[str] = Counter()
        """Messages recorded, by kind of topic."""
        self.payload_bytes = 0
        self._sequences: dict[str, int] = {}
        self._latched: dict[str, StoredMessage] = {}
        self._index = next_index(self.directory, run_id)
        self._segment = self._open()
        self._flushed_at = clock()

    def record(self, topic: str, payload: bytes, log_time: int) -> dict[str, Any]:
        """Record one message as it came off the bus, received at `log_time` (ns since the epoch);
        its decoded body, or Rejected (and nothing written) if it does not fit its schema."""
        channel = channel_of(topic)
        body = decode(payload, channel.schema)
        self._write(topic, channel, to_json(channel.schema, body) if channel.encoding == JSON else bytes(payload), log_time)
        return body

    def record_liveliness(self, service: str, instance: str, alive: bool, log_time: int) -> None:
        """Record a service's liveliness token appearing or going."""
        topic = f"alive/{service}/{instance}"
        body = decode(encode(ALIVE, {"service": service, "instance": instance, "alive": alive}), ALIVE)
        self._write(topic, channel_of(topic), to_json(ALIVE, body), log_time)

    def tick(self) -> None:
        """Write the open chunk if it has waited `flush_seconds`; call this often."""
        now = self.clock()
        if now - self._flushed_at >= self.settings.flush_seconds:
            self._segment.writer.flush()
            self._flushed_at = now

    def close(self) -> None:
        """Finish the open file (once; later calls do nothing)."""
        if not self._segment.stream.closed:
            self._finish(self._segment)

    @property
    def current_path(self) -> Path:
        """The file being written (its `.partial` name)."""
        return self._segment.partial

    def _write(self, topic: str, channel: Channel, data: bytes, log_time: int) -> None:
        sequence = self._sequences.get(topic, 0)
        self._sequences[topic] = sequence + 1
        self._add(self._segment, topic, channel, StoredMessage(log_time, sequence, data))
        if channel.latched:
            self._latched[topic] = StoredMessage(log_time, sequence, data)
        self.counts[channel.kind] += 1
        self.payload_bytes += len(data)
        if self._segment.size() >= self.settings.segment_mb * 1024 * 1024:
            self._finish(self._segment)
            self._segment = self._open()

    def _add(self, segment: Segment, topic: str, channel: Channel, message: StoredMessage) -> None:
        channel_id = segment.channel_ids.get(topic)
        if channel_id is None:
            channel_id = segment.writer.register_channel(topic, channel.encoding, self._schema_id(segment, channel),
                                                         {SCHEMA_KEY: channel.schema.name, SCHEMA_VERSION_KEY: str(channel.schema.version)})
            segment.channel_ids[topic] = channel_id
        segment.writer.add_message(channel_id, message.log_time, message.data, message.log_time, message.sequence)

    def _schema_id(self, segment: Segment, channel: Channel) -> int:
        schema = channel.schema
        if schema.name not in segment.schema_ids:
            description = json_schema(schema) if channel.encoding == JSON else wire_schema(schema)
            segment.schema_ids[schema.name] = segment.writer.register_schema(schema.name, "jsonschema", json.dumps(description).encode())
        return segment.schema_ids[schema.name]

    def _open(self) -> Segment:
        path = segment_path(self.directory, self.run_id, self._index)
        self._index += 1
        stream = WriteThrough(path.with_name(path.name + PARTIAL_SUFFIX))
        writer = Writer(stream, chunk_size=self.settings.chunk_kb * 1024, compression=COMPRESSION[self.settings.compression])
        writer.start(profile=PROFILE, library="actgen")
        writer.add_metadata(RUN_METADATA, {"run_id": self.run_id, "file_index": str(self._index - 1)})
        writer.add_metadata(CONFIG_METADATA, self.metadata)
        segment = Segment(path, stream, writer)
        for topic, message in self._latched.items():
            self._add(segment, topic, channel_of(topic), message)
        return segment

    def _finish(self, segment: Segment) -> None:
        segment.writer.finish()
        os.fsync(segment.stream.fileno())
        segment.stream.close()
        os.replace(segment.partial, segment.path)
        self.finished.append(segment.path)
