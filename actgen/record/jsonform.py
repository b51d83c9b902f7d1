"""Messages as JSON, for the channels Foxglove plots as they are, and JSON Schemas of every message.

The JSON form of a message is its body: scalars as they are, arrays as nested lists. Reading one
back converts the lists to arrays of the schema's dtype and runs the message through the codec
(`encode` then `decode`), so a recorded message passes exactly the checks a live one passes.
Each schema also has a JSON Schema of its msgpack wire form, registered with the msgpack
channels so that a reader of the file can tell what the bytes hold.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

from actgen.bus.codec import WILDCARD, Array, ArrayMap, Field, Rejected, Scalar, ScalarMap, Schema, decode, encode

JSON_SCHEMA_DIALECT = "https://json-schema.org/draft/2020-12/schema"
SCALAR_TYPES = {str: "string", int: "integer", float: "number", bool: "boolean"}


def to_json(schema: Schema, body: Mapping[str, Any]) -> bytes:
    """The JSON form of a decoded message body."""
    fields = {name: _jsonable(schema.fields[name], value) for name, value in body.items()}
    return json.dumps(fields, separators=(",", ":")).encode()


def from_json(schema: Schema, data: bytes) -> dict[str, Any]:
    """The validated body of a message stored as JSON; Rejected as a live message would be."""
    try:
        fields = json.loads(data)
    except (UnicodeDecodeError, ValueError):
        raise Rejected("malformed", "not JSON") from None
    if not isinstance(fields, dict) or fields.keys() != schema.fields.keys():
        raise Rejected("malformed", f"not a {schema.name} body")
    body = {name: _from_jsonable(name, schema.fields[name], value) for name, value in fields.items()}
    return decode(encode(schema, body), schema)


def json_schema(schema: Schema) -> dict[str, Any]:
    """The JSON Schema of a message's JSON form."""
    return {"$schema": JSON_SCHEMA_DIALECT, "title": f"{schema.name} v{schema.version}",
            **_object({name: _json_field(spec) for name, spec in schema.fields.items()})}


def wire_schema(schema: Schema) -> dict[str, Any]:
    """The JSON Schema of a message's msgpack wire form (msgpack maps, strings, numbers and bin)."""
    body = _object({name: _wire_field(spec) for name, spec in schema.fields.items()})
    envelope = {"schema": {"const": schema.name}, "version": {"const": schema.version}, "body": body}
    return {"$schema": JSON_SCHEMA_DIALECT, "title": f"{schema.name} v{schema.version} (msgpack)", **_object(envelope)}


def _jsonable(spec: Field, value: Any) -> Any:
    return np.asarray(value).tolist() if isinstance(spec, Array) else value


def _from_jsonable(name: str, spec: Field, value: Any) -> Any:
    if not isinstance(spec, Array):
        return value
    dtype = np.dtype(spec.dtypes[0])
    try:
        array = np.asarray(value)
    except ValueError:  # ragged lists
        raise Rejected("bad_array", f"{name} is not an array of {dtype.name}") from None
    if array.size and not np.can_cast(array.dtype, dtype, casting="same_kind"):
        raise Rejected("bad_array", f"{name} is not an array of {dtype.name}")
    return array.astype(dtype)


def _object(properties: dict[str, Any]) -> dict[str, Any]:
    return {"type": "object", "properties": properties, "required": list(properties), "additionalProperties": False}


def _bounds(low: float | None, high: float | None) -> dict[str, float]:
    return {key: value for key, value in (("minimum", low), ("maximum", high)) if value is not None}


def _json_field(spec: Field) -> dict[str, Any]:
    if isinstance(spec, Scalar):
        return _scalar(spec)
    if isinstance(spec, ScalarMap):
        return {"type": "object", "additionalProperties": {"type": "number"}, "maxProperties": spec.max_items}
    if isinstance(spec, Array):
        return _nested_lists(spec)
    raise ValueError("arrays of tensors have no JSON form")


def _scalar(spec: Scalar) -> dict[str, Any]:
    schema: dict[str, Any] = {"type": SCALAR_TYPES[spec.kind]}
    if spec.kind is str:
        schema["maxLength"] = spec.max_length
        if spec.choices is not None:
            schema["enum"] = list(spec.choices)
    elif spec.kind is not bool:
        schema.update(_bounds(spec.low, spec.high))
    return schema


def _element_type(dtypes: Iterable[str]) -> str:
    kinds = {np.dtype(dtype).kind for dtype in dtypes}
    if kinds == {"b"}:
        return "boolean"
    return "integer" if kinds <= {"i", "u"} else "number"


def _nested_lists(spec: Array) -> dict[str, Any]:
    open_ended = bool(spec.shape) and spec.shape[-1] == WILDCARD
    schema: dict[str, Any] = {} if open_ended else {"type": _element_type(spec.dtypes), **_bounds(spec.low, spec.high)}
    for size in reversed(spec.shape[:-1] if open_ended else spec.shape):
        layer: dict[str, Any] = {"type": "array", "items": schema}
        if isinstance(size, int):
            layer["minItems"] = layer["maxItems"] = size
        schema = layer
    return schema


def _wire_array(dtypes: Iterable[str], shape: tuple[int | str, ...]) -> dict[str, Any]:
    dims = ", ".join("..." if size == WILDCARD else str(size) for size in shape)
    return {**_object({
        "dtype": {"enum": [np.dtype(dtype).str for dtype in dtypes]},
        "shape": {"type": "array", "items": {"type": "integer", "minimum": 0}},
        "data": {"description": "the array's bytes in C order (msgpack bin)"},
    }), "description": f"an array of shape [{dims}]"}


def _wire_field(spec: Field) -> dict[str, Any]:
    if isinstance(spec, Array):
        return _wire_array(spec.dtypes, spec.shape)
    if isinstance(spec, ArrayMap):
        return {"type": "object", "additionalProperties": _wire_array(spec.dtypes, (WILDCARD,)), "maxProperties": spec.max_items}
    return _json_field(spec)
