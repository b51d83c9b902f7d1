"""The schemas of every message on the bus (spec system.md, bus contract)."""

from __future__ import annotations

from typing import Any

import numpy as np

from actgen.bus.codec import (
    WILDCARD,
    Array,
    ArrayMap,
    Context,
    Rejected,
    Scalar,
    ScalarMap,
    Schema,
)

NAME = Scalar(str, max_length=128)
COUNT = Scalar(int, low=0)
VERSION = Scalar(int, low=0)
NUMBER = Scalar(float)
IDS = ("int64",)
OBSERVATION_DTYPES = ("uint8", "float32")


def _check_ids(name: str, ids: np.ndarray, context: Context) -> None:
    if context.num_actions is not None and ids.size and (ids.min() < 0 or ids.max() >= context.num_actions):
        raise Rejected("unknown_action", f"{name} holds ids outside [0, {context.num_actions})")


def _check_observations(body: dict[str, Any], context: Context, *names: str) -> None:
    for name in names:
        array = body[name]
        if context.observation_shape is not None and array.shape[array.ndim - len(context.observation_shape):] != context.observation_shape:
            raise Rejected("bad_shape", f"{name} observations are {array.shape}, expected [..., {list(context.observation_shape)}]")
        if context.observation_dtype is not None and array.dtype.name != context.observation_dtype:
            raise Rejected("bad_dtype", f"{name} is {array.dtype.name}, this env's observations are {context.observation_dtype}")


def _check_embeddings(body: dict[str, Any], context: Context) -> None:
    count = len(body["ids"])
    if not np.array_equal(body["ids"], np.arange(count)):
        raise Rejected("bad_ids", "embedding ids must be 0 .. A-1")
    if context.num_actions is not None and count != context.num_actions:
        raise Rejected("unknown_action", f"{count} embeddings for an env of {context.num_actions} actions")
    in_train = body["split"] == 0
    if (body["cluster"][in_train] < 0).any() or (body["cluster"][~in_train] != -1).any():
        raise Rejected("out_of_range", "clusters must be >= 0 on training actions and -1 elsewhere")


EMBEDDINGS = Schema(
    name="actgen.embeddings",
    version=1,
    fields={
        "env": NAME,
        "method": NAME,
        "model_id": NAME,
        "ids": Array(IDS, ("A",)),
        "vectors": Array(("float32",), ("A", "D")),
        "split": Array(IDS, ("A",), low=-1, high=2),
        "cluster": Array(IDS, ("A",), low=-1),
    },
    max_bytes=256 * 1024 * 1024,
    check=_check_embeddings,
)


def _check_incarnation(what: str, body: dict[str, Any], context: Context) -> None:
    """Versions count within one learner start: another start's message is not comparable."""
    if context.incarnation is not None and body["incarnation"] != context.incarnation:
        raise Rejected("wrong_incarnation", f"{what} of learner start {body['incarnation']!r}, the current one is {context.incarnation!r}")


def _check_weights(body: dict[str, Any], context: Context) -> None:
    if context.model_id is not None and body["model_id"] != context.model_id:
        raise Rejected("wrong_model", f"weights for embeddings {body['model_id']}, these are {context.model_id}")
    _check_incarnation("weights", body, context)
    if context.current_version is not None and body["version"] < context.current_version:
        raise Rejected("stale_version", f"version {body['version']} older than {context.current_version}")
    if context.tensor_shapes is not None:
        tensors = body["tensors"]
        if tensors.keys() != context.tensor_shapes.keys():
            raise Rejected("bad_tensors", "tensor names differ from the policy's")
        for name, (shape, dtype) in context.tensor_shapes.items():
            if tuple(tensors[name].shape) != tuple(shape) or tensors[name].dtype.name != dtype:
                raise Rejected("bad_tensors", f"tensor {name} is {tensors[name].dtype.name}{list(tensors[name].shape)}, expected {dtype}{list(shape)}")


WEIGHTS = Schema(
    name="actgen.weights",
    version=2,
    fields={
        "incarnation": NAME,
        "version": VERSION,
        "model_id": NAME,
        "env_steps": COUNT,
        "final": Scalar(bool),
        "published_at": NUMBER,
        "tensors": ArrayMap(),
    },
    max_bytes=512 * 1024 * 1024,
    check=_check_weights,
)


def _check_rollout(body: dict[str, Any], context: Context) -> None:
    _check_incarnation("rollout", body, context)
    if context.current_version is not None and body["version"] > context.current_version:
        raise Rejected("future_version", f"rollout of version {body['version']}, the learner is at {context.current_version}")
    if context.model_id is not None and body["model_id"] != context.model_id:
        raise Rejected("wrong_model", f"rollout made with embeddings {body['model_id']}, these are {context.model_id}")
    if context.rollout_shape is not None and body["choice"].shape != context.rollout_shape:
        raise Rejected("partial_rollout", f"{list(body['choice'].shape)} steps x envs, rollouts here are {list(context.rollout_shape)}")
    _check_ids("set_table", body["set_table"], context)
    if context.allowed_actions is not None and not context.allowed_actions[body["set_table"]].all():
        raise Rejected("untrained_action", "a set holds actions outside the training split")
    _check_observations(body, context, "obs", "last_obs", "truncated_obs")
    sets, set_size = body["set_table"].shape
    if context.set_size is not None and set_size != context.set_size:
        raise Rejected("wrong_set_size", f"sets of {set_size} actions, this run trains with sets of {context.set_size}")
    if body["set_index"].size and body["set_index"].max() >= sets:
        raise Rejected("out_of_range", "set_index points past set_table")
    choices = set_size if context.stop_choice is False else set_size + 1
    if body["choice"].size and body["choice"].max() >= choices:
        raise Rejected("unknown_action", f"a choice past the {choices} choices of a set of {set_size}")
    if context.param_dim is not None and body["params"].shape[2] != context.param_dim:
        raise Rejected("bad_shape", f"{body['params'].shape[2]} action parameters, this env's actions have {context.param_dim}")
    if len(body["truncated_obs"]) != int(body["truncated"].sum()):
        raise Rejected("bad_shape", "truncated_obs must hold one observation per truncated step")
    if (body["terminated"] & body["truncated"]).any():
        raise Rejected("out_of_range", "a step is both terminated and truncated")


ROLLOUT = Schema(
    name="actgen.rollout",
    version=2,
    fields={
        "actor": NAME,
        "sequence": COUNT,
        "incarnation": NAME,
        "version": VERSION,
        "model_id": NAME,
        "obs": Array(OBSERVATION_DTYPES, ("T", "N", WILDCARD)),
        "last_obs": Array(OBSERVATION_DTYPES, ("N", WILDCARD)),
        "truncated_obs": Array(OBSERVATION_DTYPES, ("M", WILDCARD)),
        "set_table": Array(IDS, ("S", "K")),
        "set_index": Array(("int32",), ("T", "N"), low=0),
        "choice": Array(IDS, ("T", "N"), low=0),
        "params": Array(("float32",), ("T", "N", "P"), low=-1.0, high=1.0),
        "logp": Array(("float32",), ("T", "N")),  # a log-density where actions have parameters: may be > 0
        "reward": Array(("float32",), ("T", "N")),
        "terminated": Array(("bool",), ("T", "N")),
        "truncated": Array(("bool",), ("T", "N")),
    },
    max_bytes=256 * 1024 * 1024,
    check=_check_rollout,
)


def _check_episode(body: dict[str, Any], context: Context) -> None:
    _check_ids("action_set", body["action_set"], context)


EPISODE = Schema(
    name="actgen.episode",
    version=1,
    fields={
        "actor": NAME,
        "version": VERSION,
        "env_index": COUNT,
        "episode_return": NUMBER,
        "score": NUMBER,
        "length": COUNT,
        "action_set": Array(IDS, ("K",)),
    },
    max_bytes=1024 * 1024,
    check=_check_episode,
)


def _check_frame(body: dict[str, Any], context: Context) -> None:
    _check_ids("action_set", body["action_set"], context)


FRAME = Schema(
    name="actgen.frame",
    version=1,
    fields={
        "actor": NAME,
        "version": VERSION,
        "env_index": COUNT,
        "step": COUNT,
        "image": Array(("uint8",), ("H", "W", 3)),
        "action_set": Array(IDS, ("K",)),
        "choice": COUNT,
        "params": Array(("float32",), ("P",)),
    },
    max_bytes=16 * 1024 * 1024,
    check=_check_frame,
)

METRICS = Schema(
    name="actgen.metrics",
    version=1,
    fields={
        "service": NAME,
        "instance": NAME,
        "step": COUNT,
        "time": NUMBER,
        "values": ScalarMap(),
    },
    max_bytes=1024 * 1024,
)

SPLITS = ("train", "val", "test")

EVAL = Schema(
    name="actgen.eval",
    version=1,
    fields={
        "split": Scalar(str, choices=SPLITS),
        "phase": Scalar(str, choices=("validation", "final")),
        "version": VERSION,
        "metric": NAME,
        "episodes": COUNT,
        "score": NUMBER,
        "ci95": NUMBER,
        "episode_return": NUMBER,
    },
    max_bytes=64 * 1024,
)

CONTROL = Schema(
    name="actgen.control",
    version=1,
    fields={"command": Scalar(str, choices=("stop", "finish")), "reason": Scalar(str, max_length=1024)},
    max_bytes=64 * 1024,
)

ALL = (EMBEDDINGS, WEIGHTS, ROLLOUT, EPISODE, FRAME, METRICS, EVAL, CONTROL)
