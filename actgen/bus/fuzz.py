"""Hostile messages: what a fuzzer publishes to show that every receiver refuses them.

`hostile_messages(schema, body, rng)` turns one valid message into many that are malformed,
truncated, oversized, of another schema or version, with missing, unknown or mistyped fields,
with NaN or infinite values, out-of-range action ids, a partial rollout, a version from the
future, or weights of a learner start that does not exist. Each comes with the rejection reason
a receiver that knows the run (`Context`) must give it, so a test can check the count of every
reason. No zenoh here: `tools/fuzz_bus.py` publishes them.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import msgpack
import numpy as np

from actgen.bus import schemas
from actgen.bus.codec import Array, ArrayMap, Scalar, ScalarMap, Schema, array_payload, encode

FORGED_INCARNATION = "forged-learner-start"
"""The learner start a forged weights message claims: no learner ever has it."""
FUTURE_VERSIONS = 1_000_000
"""How far ahead a version 'from the future' is."""
UNKNOWN_ACTION_ID = 2**40
"""An action id no environment has."""


@dataclass(frozen=True)
class HostileMessage:
    kind: str
    """What was done to the message (the fuzzer's report counts messages by kind)."""
    reason: str
    """The rejection reason a receiver that knows the run must give (codec.Rejected.reason)."""
    payload: bytes


Wire = dict[str, Any]
"""A message as it is on the wire, unpacked: {"schema", "version", "body"} with arrays as maps."""
Mutation = Callable[[Wire], None]


def hostile_messages(schema: Schema, body: Mapping[str, Any], rng: np.random.Generator, oversized_limit: int | None = None) -> list[HostileMessage]:
    """Hostile variants of one valid message of `schema`; the oversized one only if it is at most
    `oversized_limit` bytes (the largest schemas allow hundreds of MiB)."""
    valid = encode(schema, body)
    wire = msgpack.unpackb(valid, raw=False)
    messages = [
        HostileMessage("garbage", "malformed", _garbage(rng)),
        HostileMessage("not_a_message", "malformed", msgpack.packb([schema.name, schema.version], use_bin_type=True)),
        HostileMessage("truncated", "malformed", valid[: int(rng.integers(1, len(valid)))]),
    ]
    if oversized_limit is None or schema.max_bytes + 1 <= oversized_limit:
        messages.append(HostileMessage("oversized", "oversized", valid + bytes(schema.max_bytes + 1 - len(valid))))
    mutations = [*_envelope_mutations(schema, wire), *_field_mutations(schema, wire), *SPECIFIC.get(schema.name, lambda w: [])(wire)]
    for kind, reason, mutate in mutations:
        mutated = copy.deepcopy(wire)
        mutate(mutated)
        messages.append(HostileMessage(kind, reason, msgpack.packb(mutated, use_bin_type=True)))
    return messages


def _garbage(rng: np.random.Generator) -> bytes:
    # 0xc1 is the one byte msgpack never uses, so the bytes can never be read as a message.
    return b"\xc1" + rng.bytes(int(rng.integers(8, 256)))


def _set(path: tuple[str, ...], value: Any) -> Mutation:
    def mutate(wire: Wire) -> None:
        node = wire
        for part in path[:-1]:
            node = node[part]
        node[path[-1]] = value
    return mutate


def _envelope_mutations(schema: Schema, wire: Wire) -> list[tuple[str, str, Mutation]]:
    other = next(s.name for s in schemas.ALL if s.name != schema.name)
    first = next(iter(schema.fields))
    return [
        ("wrong_schema", "wrong_schema", _set(("schema",), other)),
        ("wrong_version", "wrong_version", _set(("version",), schema.version + 1)),
        ("boolean_version", "wrong_version", _set(("version",), True)),
        ("missing_field", "missing_field", lambda w: w["body"].pop(first)),
        ("unknown_field", "unknown_field", _set(("body", "injected"), 1)),
        ("mistyped_field", "bad_type", _set(("body", first), [1, 2, 3])),
    ]


def _field_mutations(schema: Schema, wire: Wire) -> list[tuple[str, str, Mutation]]:
    """NaN and infinities in the first float array and number, a bad dtype, a short array."""
    body = wire["body"]
    mutations: list[tuple[str, str, Mutation]] = []
    floats = [name for name, spec in schema.fields.items() if _is_float_array(spec, body[name])]
    if floats:
        mutations += [("nan_array", "non_finite", _poke(floats[0], math.nan)), ("inf_array", "non_finite", _poke(floats[0], math.inf))]
    numbers = [name for name, spec in schema.fields.items() if isinstance(spec, Scalar) and spec.kind is float]
    if numbers:
        mutations.append(("nan_number", "non_finite", _set(("body", numbers[0]), math.nan)))
    arrays = [name for name, spec in schema.fields.items() if isinstance(spec, Array)]
    if arrays:
        mutations.append(("object_dtype", "bad_dtype", _set(("body", arrays[0], "dtype"), "|O")))
        mutations.append(("short_array", "bad_array", lambda w: _shorten(w["body"][arrays[0]])))
    multibyte = [name for name in arrays if np.dtype(body[name]["dtype"]).itemsize > 1]
    if multibyte:
        swapped = np.dtype(body[multibyte[0]]["dtype"]).newbyteorder("S").str
        mutations.append(("byte_swapped", "bad_dtype", _set(("body", multibyte[0], "dtype"), swapped)))
    for name, spec in schema.fields.items():
        if isinstance(spec, ArrayMap) and body[name]:
            tensor = next(iter(body[name]))
            mutations.append(("nan_tensor", "non_finite", lambda w, n=name, t=tensor: _poke_array(w["body"][n][t], math.nan)))
        if isinstance(spec, ScalarMap):
            mutations.append(("nan_metric", "non_finite", _set(("body", name, "injected"), math.nan)))
    return mutations


def _is_float_array(spec: Any, value: Any) -> bool:
    return isinstance(spec, Array) and spec.finite and np.dtype(value["dtype"]).kind == "f" and math.prod(value["shape"]) > 0


def _poke(name: str, number: float) -> Mutation:
    return lambda wire: _poke_array(wire["body"][name], number)


def _poke_array(value: dict, number: float) -> None:
    array = np.frombuffer(value["data"], dtype=value["dtype"]).copy()
    array[0] = number
    value["data"] = array.tobytes()


def _shorten(value: dict) -> None:
    """Bytes that no longer fill the array's shape: one element fewer (or one byte, if empty)."""
    data = value["data"]
    value["data"] = data[: len(data) - np.dtype(value["dtype"]).itemsize] if data else b"\0"


def _array(value: dict) -> np.ndarray:
    return np.frombuffer(value["data"], dtype=value["dtype"]).reshape(value["shape"]).copy()


def _replace_array(name: str, change: Callable[[np.ndarray], np.ndarray]) -> Mutation:
    def mutate(wire: Wire) -> None:
        wire["body"][name] = array_payload(change(_array(wire["body"][name])))
    return mutate


def _with_first(value: Any) -> Callable[[np.ndarray], np.ndarray]:
    def change(array: np.ndarray) -> np.ndarray:
        array.flat[0] = value
        return array
    return change


def _rollout_mutations(wire: Wire) -> list[tuple[str, str, Mutation]]:
    body = wire["body"]
    set_size = body["set_table"]["shape"][1]
    mutations = [
        ("forged_incarnation", "wrong_incarnation", _set(("body", "incarnation"), FORGED_INCARNATION)),
        ("future_version", "future_version", _set(("body", "version"), body["version"] + FUTURE_VERSIONS)),
        ("partial_rollout", "partial_rollout", _drop_last_step),
        ("unknown_action_id", "unknown_action", _replace_array("set_table", _with_first(UNKNOWN_ACTION_ID))),
        ("choice_outside_set", "unknown_action", _replace_array("choice", _with_first(set_size + 1))),
    ]
    if body["params"]["shape"][-1]:
        mutations.append(("parameter_outside_range", "out_of_range", _replace_array("params", _with_first(2.0))))
    return mutations


def _drop_last_step(wire: Wire) -> None:
    """A rollout cut short after its second-last step, every per-step array consistent."""
    body = wire["body"]
    truncated = _array(body["truncated"])
    kept_truncations = int(truncated[:-1].sum())
    for name, spec in schemas.ROLLOUT.fields.items():
        if isinstance(spec, Array) and spec.shape[0] == "T":
            body[name] = array_payload(_array(body[name])[:-1])
    body["truncated_obs"] = array_payload(_array(body["truncated_obs"])[:kept_truncations])


def _weights_mutations(wire: Wire) -> list[tuple[str, str, Mutation]]:
    tensors = wire["body"]["tensors"]
    first = next(iter(tensors))
    future = {"incarnation": FORGED_INCARNATION, "version": wire["body"]["version"] + FUTURE_VERSIONS}
    return [
        ("future_version_forged_start", "wrong_incarnation", lambda w: w["body"].update(future)),
        ("final_forged_start", "wrong_incarnation", lambda w: w["body"].update(incarnation=FORGED_INCARNATION, final=True)),
        ("tensor_wrong_shape", "bad_tensors", lambda w: w["body"]["tensors"].update({first: array_payload(np.zeros(3, np.float32))})),
        ("tensor_unknown_name", "bad_tensors", lambda w: w["body"]["tensors"].update(injected=array_payload(np.zeros(1, np.float32)))),
    ]


def _embeddings_mutations(wire: Wire) -> list[tuple[str, str, Mutation]]:
    return [("ids_out_of_order", "bad_ids", _replace_array("ids", lambda ids: ids[::-1].copy()))]


def _action_set_mutations(wire: Wire) -> list[tuple[str, str, Mutation]]:
    return [("unknown_action_id", "unknown_action", _replace_array("action_set", _with_first(UNKNOWN_ACTION_ID)))]


SPECIFIC: dict[str, Callable[[Wire], list[tuple[str, str, Mutation]]]] = {
    schemas.ROLLOUT.name: _rollout_mutations,
    schemas.WEIGHTS.name: _weights_mutations,
    schemas.EMBEDDINGS.name: _embeddings_mutations,
    schemas.EPISODE.name: _action_set_mutations,
    schemas.FRAME.name: _action_set_mutations,
    schemas.CONTROL.name: lambda wire: [("unknown_command", "out_of_range", _set(("body", "command"), "shutdown-everything"))],
    schemas.EVAL.name: lambda wire: [("unknown_split", "out_of_range", _set(("body", "split"), "secret"))],
}
"""Mutations that only make sense for one schema (what its receivers check against the run)."""


def companion_bodies(rollout: Mapping[str, Any]) -> dict[str, tuple[Schema, dict[str, Any]]]:
    """Valid bodies of the small messages (episodes, frames, metrics, evaluations, control), by
    topic, that fit the run a real rollout came from: what a fuzzer mutates where it has seen none."""
    action_set = np.asarray(rollout["set_table"][0])
    actor = rollout["actor"]
    return {
        f"episodes/{actor}": (schemas.EPISODE, {"actor": actor, "version": rollout["version"], "env_index": 0, "episode_return": 1.0,
                                                 "score": 1.0, "length": 3, "action_set": action_set}),
        f"frames/{actor}": (schemas.FRAME, {"actor": actor, "version": rollout["version"], "env_index": 0, "step": 0,
                                             "image": np.zeros((8, 8, 3), np.uint8), "action_set": action_set, "choice": 0,
                                             "params": np.zeros(rollout["params"].shape[-1], np.float32)}),
        "metrics/learner/0": (schemas.METRICS, {"service": "learner", "instance": "0", "step": 0, "time": 0.0, "values": {"loss": 1.0}}),
        "eval/val": (schemas.EVAL, {"split": "val", "phase": "validation", "version": 0, "metric": "success", "episodes": 1,
                                    "score": 0.5, "ci95": 0.1, "episode_return": 0.5}),
        "control": (schemas.CONTROL, {"command": "stop", "reason": "fuzz"}),
    }
