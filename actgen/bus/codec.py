"""The message codec: msgpack maps that name their schema and version, validated on the way in.

A message on the wire is `{"schema": name, "version": v, "body": {field: value}}`. Numpy arrays
travel as `{"dtype": "<f4", "shape": [...], "data": <raw bytes>}` and are decoded as read-only
views over the payload, without a copy. `decode` checks everything a schema declares (fields,
types, dtypes, shapes with named dimensions, finite values, value ranges) and then the schema's
own checks against what the receiver knows (`Context`); whatever does not fit raises `Rejected`
with a short reason, which receivers count (`RejectionCounter`) and drop.
"""

from __future__ import annotations

import logging
import math
import time
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import msgpack
import numpy as np

log = logging.getLogger("actgen.bus")

WILDCARD = "*"
"""In an array's shape: any number of further dimensions (an observation's shape, say)."""


class Rejected(Exception):
    """A message that does not fit its schema; `reason` is a short category for counting."""

    def __init__(self, reason: str, detail: str):
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail


@dataclass(frozen=True)
class Context:
    """What the receiver knows, against which messages are checked (None: not checked)."""

    num_actions: int | None = None
    embedding_dim: int | None = None
    observation_shape: tuple[int, ...] | None = None
    observation_dtype: str | None = None
    current_version: int | None = None
    model_id: str | None = None
    tensor_shapes: Mapping[str, tuple[tuple[int, ...], str]] | None = None
    """The (shape, dtype name) of every tensor of the receiver's model."""
    incarnation: str | None = None
    """The learner start whose weights and rollouts are current (a restart gets a new one)."""
    rollout_shape: tuple[int, int] | None = None
    """(steps, envs) of every rollout: anything else is a partial rollout."""
    set_size: int | None = None
    """Actions in every available set of a rollout (the run's training set size)."""
    allowed_actions: np.ndarray | None = None
    """bool [num_actions]: the actions a rollout's sets may hold (the training split's), so that a
    misconfigured or foreign actor cannot train the policy on validation or test actions."""
    stop_choice: bool | None = None
    """Whether a choice one past the set (stop) is valid; None: allowed, not checked."""
    param_dim: int | None = None


@dataclass(frozen=True)
class Scalar:
    kind: type
    low: float | None = None
    high: float | None = None
    choices: tuple[str, ...] | None = None
    max_length: int = 256


@dataclass(frozen=True)
class Array:
    dtypes: tuple[str, ...]
    shape: tuple[int | str, ...]
    """Each entry a size, a dimension name (equal wherever it appears in one message), or a
    trailing WILDCARD for any further dimensions."""
    low: float | None = None
    high: float | None = None
    finite: bool = True


@dataclass(frozen=True)
class ArrayMap:
    """A map from names to float arrays (a model's tensors)."""

    dtypes: tuple[str, ...] = ("float32", "float64")
    max_items: int = 1024


@dataclass(frozen=True)
class ScalarMap:
    """A map from names to finite numbers (metrics)."""

    max_items: int = 512


Field = Scalar | Array | ArrayMap | ScalarMap


@dataclass(frozen=True)
class Schema:
    name: str
    version: int
    fields: dict[str, Field]
    max_bytes: int = 64 * 1024 * 1024
    check: Callable[[dict[str, Any], Context], None] | None = None
    """Checks against the receiver's context; raises Rejected."""


def encode(schema: Schema, body: Mapping[str, Any]) -> bytes:
    """The wire form of a message; the body must hold exactly the schema's fields."""
    missing = schema.fields.keys() - body.keys()
    extra = body.keys() - schema.fields.keys()
    if missing or extra:
        raise ValueError(f"{schema.name}: missing {sorted(missing)}, unknown {sorted(extra)}")
    packed = {name: _pack_value(schema.fields[name], value) for name, value in body.items()}
    return msgpack.packb({"schema": schema.name, "version": schema.version, "body": packed}, use_bin_type=True)


def decode(payload: bytes | bytearray | memoryview, schema: Schema, context: Context | None = None) -> dict[str, Any]:
    """The validated body of a message, or Rejected."""
    if len(payload) > schema.max_bytes:
        raise Rejected("oversized", f"{len(payload)} bytes > {schema.max_bytes}")
    try:
        message = msgpack.unpackb(payload, raw=False, strict_map_key=True, use_list=True)
    except Exception as error:  # msgpack raises many types for a damaged payload
        raise Rejected("malformed", f"not msgpack: {type(error).__name__}") from None
    if not isinstance(message, dict) or not {"schema", "version", "body"} <= message.keys():
        raise Rejected("malformed", "not an actgen message map")
    if message["schema"] != schema.name:
        raise Rejected("wrong_schema", f"{message['schema']!r} where {schema.name!r} was expected")
    if type(message["version"]) is not int or message["version"] != schema.version:  # True == 1 in Python
        raise Rejected("wrong_version", f"{schema.name} version {message['version']!r}, this actgen reads {schema.version}")
    body = message["body"]
    if not isinstance(body, dict):
        raise Rejected("malformed", "body is not a map")
    missing = schema.fields.keys() - body.keys()
    extra = body.keys() - schema.fields.keys()
    if missing:
        raise Rejected("missing_field", ", ".join(sorted(missing)))
    if extra:
        raise Rejected("unknown_field", ", ".join(sorted(map(str, extra))))
    dims: dict[str, int] = {}
    decoded = {name: _unpack_value(name, spec, body[name], dims) for name, spec in schema.fields.items()}
    if schema.check is not None:
        schema.check(decoded, context or Context())
    return decoded


class RejectionCounter:
    """Counts rejected messages by reason, and logs them (at most once a second per reason)."""

    def __init__(self, service: str):
        self.service = service
        self.counts: Counter[str] = Counter()
        self._last_logged: dict[str, float] = {}

    def add(self, rejected: Rejected, key: str) -> None:
        self.counts[rejected.reason] += 1
        now = time.monotonic()
        if now - self._last_logged.get(rejected.reason, -math.inf) >= 1.0:
            self._last_logged[rejected.reason] = now
            log.warning("%s dropped a message on %s: %s (%d so far)", self.service, key, rejected, self.counts[rejected.reason])

    def total(self) -> int:
        return sum(self.counts.values())

    def metrics(self) -> dict[str, float]:
        return {f"rejected/{reason}": float(count) for reason, count in sorted(self.counts.items())}


def array_payload(array: np.ndarray) -> dict[str, Any]:
    array = np.require(array, requirements="C")
    return {"dtype": array.dtype.str, "shape": list(array.shape), "data": array.tobytes()}


def _pack_value(spec: Field, value: Any) -> Any:
    if isinstance(spec, Array):
        return array_payload(np.asarray(value))
    if isinstance(spec, ArrayMap):
        return {name: array_payload(np.asarray(tensor)) for name, tensor in value.items()}
    if isinstance(spec, ScalarMap):
        return {name: float(number) for name, number in value.items()}
    return value


def _unpack_value(name: str, spec: Field, value: Any, dims: dict[str, int]) -> Any:
    if isinstance(spec, Scalar):
        return _scalar(name, spec, value)
    if isinstance(spec, Array):
        return _array(name, spec, value, dims)
    if isinstance(spec, ArrayMap):
        if not isinstance(value, dict) or len(value) > spec.max_items:
            raise Rejected("bad_type", f"{name} must be a map of at most {spec.max_items} arrays")
        return {str(key): _array(f"{name}.{key}", Array(spec.dtypes, (WILDCARD,)), tensor, {}) for key, tensor in value.items()}
    if not isinstance(value, dict) or len(value) > spec.max_items:
        raise Rejected("bad_type", f"{name} must be a map of at most {spec.max_items} numbers")
    numbers = {}
    for key, number in value.items():
        if isinstance(number, bool) or not isinstance(number, int | float):
            raise Rejected("bad_type", f"{name}.{key} is not a number")
        if not math.isfinite(number):
            raise Rejected("non_finite", f"{name}.{key} is {number}")
        numbers[str(key)] = float(number)
    return numbers


def _scalar(name: str, spec: Scalar, value: Any) -> Any:
    if spec.kind is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if not isinstance(value, spec.kind) or (spec.kind is int and isinstance(value, bool)):
        raise Rejected("bad_type", f"{name} must be {spec.kind.__name__}, got {type(value).__name__}")
    if spec.kind is str:
        if len(value) > spec.max_length:
            raise Rejected("out_of_range", f"{name} longer than {spec.max_length}")
        if spec.choices is not None and value not in spec.choices:
            raise Rejected("out_of_range", f"{name} = {value!r} not one of {spec.choices}")
        return value
    if spec.kind is float and not math.isfinite(value):
        raise Rejected("non_finite", f"{name} is {value}")
    if (spec.low is not None and value < spec.low) or (spec.high is not None and value > spec.high):
        raise Rejected("out_of_range", f"{name} = {value} outside [{spec.low}, {spec.high}]")
    return value


def _array(name: str, spec: Array, value: Any, dims: dict[str, int]) -> np.ndarray:
    if not isinstance(value, dict) or value.keys() != {"dtype", "shape", "data"}:
        raise Rejected("bad_type", f"{name} is not an array")
    try:
        dtype = np.dtype(value["dtype"])
    except (TypeError, ValueError):
        raise Rejected("bad_dtype", f"{name} has dtype {value['dtype']!r}") from None
    if dtype.name not in spec.dtypes or dtype.hasobject:
        raise Rejected("bad_dtype", f"{name} is {dtype.name}, expected one of {spec.dtypes}")
    if dtype != dtype.newbyteorder("="):
        raise Rejected("bad_dtype", f"{name} is {value['dtype']!r}: arrays travel in this machine's byte order")
    shape = value["shape"]
    if not isinstance(shape, list) or not all(isinstance(size, int) and not isinstance(size, bool) and size >= 0 for size in shape):
        raise Rejected("bad_shape", f"{name} has shape {shape!r}")
    data = value["data"]
    if not isinstance(data, bytes) or len(data) != math.prod(shape) * dtype.itemsize:
        raise Rejected("bad_array", f"{name}: {len(data) if isinstance(data, bytes) else '?'} bytes do not fill {shape} {dtype.name}")
    _check_shape(name, spec.shape, shape, dims)
    try:
        array = np.frombuffer(data, dtype=dtype).reshape(shape)
    except ValueError as error:  # more dimensions than numpy allows, or sizes that overflow
        raise Rejected("bad_shape", f"{name} cannot have shape {shape}: {error}") from None
    if array.size and dtype.kind == "f" and spec.finite and not np.isfinite(array).all():
        raise Rejected("non_finite", f"{name} holds NaN or infinite values")
    if array.size and ((spec.low is not None and array.min() < spec.low) or (spec.high is not None and array.max() > spec.high)):
        raise Rejected("out_of_range", f"{name} outside [{spec.low}, {spec.high}]")
    return array


def _check_shape(name: str, expected: tuple[int | str, ...], actual: list[int], dims: dict[str, int]) -> None:
    open_ended = bool(expected) and expected[-1] == WILDCARD
    fixed = expected[:-1] if open_ended else expected
    if len(actual) < len(fixed) or (not open_ended and len(actual) != len(fixed)):
        raise Rejected("bad_shape", f"{name} has shape {actual}, expected {list(expected)}")
    for size, want in zip(actual, fixed):
        if isinstance(want, int):
            if size != want:
                raise Rejected("bad_shape", f"{name} has shape {actual}, expected {list(expected)}")
        elif dims.setdefault(want, size) != size:
            raise Rejected("bad_shape", f"{name}: dimension {want} is {size} here and {dims[want]} elsewhere")
    if open_ended:
        rest = tuple(actual[len(fixed) :])
        if dims.setdefault(WILDCARD, rest) != rest:
            raise Rejected("bad_shape", f"{name}: trailing dimensions {list(rest)} differ from {list(dims[WILDCARD])}")
