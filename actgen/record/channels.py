"""What each topic of a run carries, and how the recorder stores it.

A topic is a bus key relative to the run root (`rollouts/actor-0`, see `actgen.bus.keys`). Its
first chunk names the message schema; the small messages (metrics, episodes, evaluations,
control, liveliness) are stored as JSON that Foxglove can plot, the bulky ones (rollouts,
weights, embeddings, frames) as their msgpack wire bytes. Latched topics are the ones a reader
needs from the start of any file: the recorder repeats their latest message at the head of
every new file.
"""

from __future__ import annotations

from dataclasses import dataclass

from actgen.bus import schemas
from actgen.bus.codec import Rejected, Scalar, Schema

JSON = "json"
MSGPACK = "msgpack"

ALIVE = Schema(
    name="actgen.alive",
    version=1,
    fields={"service": schemas.NAME, "instance": schemas.NAME, "alive": Scalar(bool)},
    max_bytes=4096,
)
"""A service's liveliness token appearing (alive) or going (the service stopped or died)."""


@dataclass(frozen=True)
class Channel:
    """How one family of topics is recorded."""

    kind: str
    schema: Schema
    encoding: str
    chunks: int
    """Key chunks of the topic, the kind included (`metrics/learner/0`: 3)."""
    latched: bool = False


CHANNELS = {
    channel.kind: channel
    for channel in (
        Channel("embeddings", schemas.EMBEDDINGS, MSGPACK, 1, latched=True),
        Channel("weights", schemas.WEIGHTS, MSGPACK, 1, latched=True),
        Channel("rollouts", schemas.ROLLOUT, MSGPACK, 2),
        Channel("frames", schemas.FRAME, MSGPACK, 2),
        Channel("episodes", schemas.EPISODE, JSON, 2),
        Channel("metrics", schemas.METRICS, JSON, 3),
        Channel("eval", schemas.EVAL, JSON, 2),
        Channel("control", schemas.CONTROL, JSON, 1),
        Channel("alive", ALIVE, JSON, 3),
    )
}


def channel_of(topic: str) -> Channel:
    """The channel a topic belongs to; Rejected for a topic outside the bus contract."""
    parts = topic.split("/")
    channel = CHANNELS.get(parts[0])
    if channel is None or len(parts) != channel.chunks or not all(parts):
        raise Rejected("unknown_topic", f"{topic!r} is not a topic of the bus contract")
    return channel


def topic_pattern(kind: str) -> str:
    """A key expression (relative to the run root) matching every topic of a kind (`metrics/*/*`)."""
    return "/".join([kind] + ["*"] * (CHANNELS[kind].chunks - 1))
