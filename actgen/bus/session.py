"""zenoh sessions from a `BusConfig`: loopback only and no multicast scouting unless asked otherwise.

One session per process; callbacks are never used (subscribers get channels), so a service's own
thread does every zenoh call; sessions are closed on exit (an unclosed session can hang the
interpreter at exit, reference libraries.md B11).
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from contextlib import contextmanager

import zenoh

from actgen.bus.schemas import ALL
from actgen.config import BusConfig
from actgen.errors import UserError

ENVELOPE_BYTES = 1024 * 1024
"""Room for a message's envelope (schema name, version, field names) and zenoh's own headers."""
LARGEST_MESSAGE_BYTES = max(schema.max_bytes for schema in ALL) + ENVELOPE_BYTES
"""What a session takes in by default: the largest message a schema allows (weights)."""

Session = zenoh.Session
"""A bus session, for annotations outside actgen.bus (which alone imports zenoh)."""


def zenoh_config(bus: BusConfig) -> zenoh.Config:
    """The zenoh configuration a `BusConfig` describes, with the transport's message limit set."""
    config = _base_config(bus)
    config.insert_json5("transport/link/rx/max_message_size", json.dumps(max_message_bytes(bus)))
    return config


def max_message_bytes(bus: BusConfig) -> int:
    """The largest message (fragments reassembled) a session of `bus` takes in; zenoh drops larger
    ones before they are assembled, so they cannot hold a link for long or fill memory."""
    return LARGEST_MESSAGE_BYTES if bus.max_message_mib is None else int(bus.max_message_mib * 1024 * 1024)


def _base_config(bus: BusConfig) -> zenoh.Config:
    if bus.config_file:
        try:
            return zenoh.Config.from_file(bus.config_file)
        except Exception as error:  # zenoh raises its own error types for a bad file
            raise UserError(f"cannot load zenoh config {bus.config_file}: {error}") from None
    config = zenoh.Config()
    config.insert_json5("mode", json.dumps(bus.mode))
    config.insert_json5("listen/endpoints", json.dumps(bus.listen))
    config.insert_json5("connect/endpoints", json.dumps(bus.connect))
    config.insert_json5("scouting/multicast/enabled", json.dumps(bus.multicast_scouting))
    config.insert_json5("transport/link/tx/lease", json.dumps(bus.lease_ms))
    return config


def effective_settings(config: zenoh.Config) -> dict:
    """The settings that decide who can reach a session: mode, endpoints, scouting."""
    return {
        "mode": json.loads(config.get_json("mode")),
        "listen": json.loads(config.get_json("listen/endpoints")),
        "connect": json.loads(config.get_json("connect/endpoints")),
        "multicast_scouting": json.loads(config.get_json("scouting/multicast/enabled")),
    }


@contextmanager
def open_session(bus: BusConfig) -> Iterator[zenoh.Session]:
    """An open zenoh session, closed when the block ends."""
    try:
        session = zenoh.open(zenoh_config(bus))
    except zenoh.ZError as error:
        raise UserError(f"cannot open the zenoh session: {error}") from None
    try:
        yield session
    finally:
        session.close()
