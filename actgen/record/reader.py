"""Reading a run's MCAP files back: messages in time order, the run's config, and salvage.

A finished file is read through its index (`mcap.reader.make_reader`); an unfinished one (the
recorder was killed, `<name>.partial`) cannot be, and `salvage` copies every complete chunk of it
into a new, finished file (`mcap.stream_reader.StreamReader` reads records in order; the first
damaged or cut-off record ends the copy).
"""

from __future__ import annotations

import json
import logging
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

from mcap.exceptions import EndOfFile, McapError
from mcap.reader import make_reader
from mcap.records import Attachment, Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import Writer
from pydantic import ValidationError

from actgen.bus.codec import Rejected, decode
from actgen.config import RunConfig
from actgen.errors import UserError
from actgen.fileio import atomic_write
from actgen.record.channels import JSON, channel_of
from actgen.record.jsonform import from_json
from actgen.record.writer import CONFIG_METADATA, PARTIAL_SUFFIX, PROFILE, RUN_METADATA, SCHEMA_KEY, SCHEMA_VERSION_KEY

log = logging.getLogger("actgen.record")

MCAP_MAGIC = b"\x89MCAP0\r\n"
SALVAGED_SUFFIX = ".salvaged.mcap"


@dataclass(frozen=True)
class RecordedMessage:
    """One message as stored: its topic, the recorder's clock (ns since the epoch), its bytes."""

    topic: str
    log_time: int
    data: bytes
    encoding: str
    schema_name: str
    schema_version: int

    def body(self) -> dict[str, Any]:
        """The message decoded and validated as a live one would be; Rejected otherwise."""
        schema = channel_of(self.topic).schema
        if (self.schema_name, self.schema_version) != (schema.name, schema.version):
            raise Rejected("wrong_version", f"{self.topic} holds {self.schema_name} v{self.schema_version}, "
                                            f"this actgen reads {schema.name} v{schema.version}")
        return from_json(schema, self.data) if self.encoding == JSON else decode(self.data, schema)


def is_finished(path: Path) -> bool:
    """Whether an MCAP file ends with its closing magic (written last, after the index)."""
    with open(path, "rb") as stream:
        head = stream.read(len(MCAP_MAGIC))
        if head != MCAP_MAGIC:
            raise UserError(f"{path} is not an MCAP file")
        stream.seek(0, 2)
        if stream.tell() < 2 * len(MCAP_MAGIC):
            return False
        stream.seek(-len(MCAP_MAGIC), 2)
        return stream.read() == MCAP_MAGIC


def recording_files(paths: Iterable[str | Path]) -> list[Path]:
    """The finished MCAP files named by `paths`: files, or directories of a run's files (in order)."""
    files: list[Path] = []
    for path in map(Path, paths):
        if path.is_dir():
            found = sorted(path.glob("*.mcap"))
            for unfinished in sorted(path.glob("*.mcap" + PARTIAL_SUFFIX)):
                log.warning("skipping %s: unfinished (recover it with `actgen salvage %s`)", unfinished, unfinished)
            if not found:
                raise UserError(f"no finished .mcap files in {path}")
            files.extend(found)
        elif not path.is_file():
            raise UserError(f"no such recording: {path}")
        elif not is_finished(path):
            raise UserError(f"{path} is unfinished (the recorder did not stop cleanly): recover it with `actgen salvage {path}`")
        else:
            files.append(path)
    return files


def read_messages(files: Iterable[Path]) -> Iterator[RecordedMessage]:
    """Every message of `files` (finished MCAP), each file in log-time order; the latched messages
    a file repeats from the one before it are read once."""
    seen: set[tuple[str, int, int]] = set()
    for path in files:
        for channel, message in _messages(path):
            recorded = _recorded(channel, message)
            if _is_latched(recorded.topic):
                key = (recorded.topic, message.log_time, message.sequence)
                if key in seen:
                    continue
                seen.add(key)
            yield recorded


def _messages(path: Path) -> Iterator[tuple[Channel, Message]]:
    with open(path, "rb") as stream:
        try:
            for _, channel, message in _reader(path, stream).iter_messages(log_time_order=True):
                yield channel, message
        except McapError as error:
            raise UserError(f"cannot read {path}: it is damaged ({type(error).__name__}: {error})") from None


def message_count(files: Iterable[Path]) -> int:
    """How many messages `files` hold (repeated latched messages included)."""
    total = 0
    for path in files:
        with open(path, "rb") as stream:
            summary = _reader(path, stream).get_summary()
            total += summary.statistics.message_count if summary and summary.statistics else 0
    return total


def read_metadata(path: Path, name: str) -> dict[str, str]:
    """The metadata record `name` of a recorded file."""
    with open(path, "rb") as stream:
        for metadata in _reader(path, stream).iter_metadata():
            if metadata.name == name:
                return metadata.metadata
    raise UserError(f"{path} holds no {name} metadata (was it written by the actgen recorder?)")


def read_config(path: Path) -> RunConfig:
    """The resolved config a recorded file carries."""
    return _config(path, read_metadata(path, CONFIG_METADATA))


def read_run_id(path: Path) -> str:
    return read_metadata(path, RUN_METADATA)["run_id"]


def _config(path: Path, flat: dict[str, str]) -> RunConfig:
    values: dict[str, Any] = {}
    for key, text in flat.items():
        *parents, leaf = key.split(".")
        node = values
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = json.loads(text)
    try:
        return RunConfig.model_validate(values)
    except ValidationError as error:
        raise UserError(f"the config recorded in {path} does not fit this actgen: {error.errors()[0]['msg']}") from None


@dataclass(frozen=True)
class SalvageReport:
    output: Path
    messages: int
    channels: int
    stopped_by: str
    """What ended the copy: the file's end (cut off mid-chunk, as a killed recorder leaves it) or a
    damaged record."""


def salvage_output(path: Path) -> Path:
    """Where `salvage` writes by default: `X.mcap` for `X.mcap.partial`, else `X.salvaged.mcap`."""
    if path.name.endswith(PARTIAL_SUFFIX):
        return path.with_name(path.name.removesuffix(PARTIAL_SUFFIX))
    return path.with_name(path.name.removesuffix(".mcap") + SALVAGED_SUFFIX)


def salvage(path: str | Path, output: str | Path | None = None) -> SalvageReport:
    """Copy every complete chunk of an unfinished MCAP file into a finished one."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"no such file: {path}")
    if is_finished(path):
        raise UserError(f"{path} is a finished MCAP file: there is nothing to salvage")
    target = Path(output) if output is not None else salvage_output(path)
    report: dict[str, Any] = {}
    atomic_write(target, lambda stream: report.update(_copy_complete_records(path, stream)))
    return SalvageReport(target, **report)


def _copy_complete_records(path: Path, out: BinaryIO) -> dict[str, Any]:
    writer = Writer(out)
    writer.start(profile=PROFILE, library="actgen salvage")
    schema_ids: dict[int, int] = {0: 0}
    channel_ids: dict[int, int] = {}
    messages, stopped_by = 0, "the end of the file"
    with open(path, "rb") as stream:
        try:
            for record in StreamReader(stream, validate_crcs=True).records:
                if isinstance(record, Schema) and record.id not in schema_ids:
                    schema_ids[record.id] = writer.register_schema(record.name, record.encoding, record.data)
                elif isinstance(record, Channel) and record.id not in channel_ids:
                    channel_ids[record.id] = writer.register_channel(record.topic, record.message_encoding,
                                                                     schema_ids[record.schema_id], record.metadata)
                elif isinstance(record, Message):
                    writer.add_message(channel_ids[record.channel_id], record.log_time, record.data, record.publish_time, record.sequence)
                    messages += 1
                elif isinstance(record, Metadata):
                    writer.add_metadata(record.name, record.metadata)
                elif isinstance(record, Attachment):
                    writer.add_attachment(record.create_time, record.log_time, record.name, record.media_type, record.data)
        except EndOfFile:
            pass
        except Exception as error:  # a damaged record raises any of several types
            stopped_by = f"a damaged record ({type(error).__name__}: {error})"
    writer.finish()
    return {"messages": messages, "channels": len(channel_ids), "stopped_by": stopped_by}


def _reader(path: Path, stream: BinaryIO):
    try:
        return make_reader(stream)
    except Exception as error:  # the mcap library raises several types for a file it cannot index
        raise UserError(f"cannot read {path}: {error}") from None


def _recorded(channel: Channel, message: Message) -> RecordedMessage:
    return RecordedMessage(
        topic=channel.topic,
        log_time=message.log_time,
        data=message.data,
        encoding=channel.message_encoding,
        schema_name=channel.metadata.get(SCHEMA_KEY, ""),
        schema_version=int(version) if (version := channel.metadata.get(SCHEMA_VERSION_KEY, "")).isdigit() else 0,
    )


def _is_latched(topic: str) -> bool:
    try:
        return channel_of(topic).latched
    except Rejected:
        return False
