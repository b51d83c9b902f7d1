"""Message types whose fields are their bus message's, one for one: their conversion to and from
bus bodies, kept out of the bus layer so that the library's types need not import it."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import fields
from typing import Any, Self


class FlatMessage:
    """A dataclass base: each field is the body field of the same name (`actgen.bus.schemas`)."""

    def to_body(self) -> dict[str, Any]:
        """The body to `encode`: every field, in the order they are declared."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_body(cls, body: Mapping[str, Any]) -> Self:
        """The message a `decode`d body holds."""
        return cls(**{f.name: body[f.name] for f in fields(cls)})
