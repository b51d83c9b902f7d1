"""Valid messages of a small made-up run, and what its receivers know (for the fuzzer's tests)."""

from __future__ import annotations

import numpy as np

from actgen.bus import schemas
from actgen.bus.codec import Context, Schema
from actgen.bus.fuzz import companion_bodies

INCARNATION = "learner-start-a"
MODEL_ID = "model-a"
NUM_ACTIONS = 20
STEPS, ENVS, SETS, SET_SIZE, PARAMS, OBS = 4, 2, 3, 4, 2, 5
TENSORS = {"utility.weight": ((2, 3), "float32"), "utility.bias": ((3,), "float32")}


def rollout_body() -> dict:
    truncated = np.zeros((STEPS, ENVS), bool)
    truncated[1, 0] = True
    terminated = np.zeros((STEPS, ENVS), bool)
    terminated[2, 1] = True
    return {
        "actor": "actor-0", "sequence": 7, "incarnation": INCARNATION, "version": 3, "model_id": MODEL_ID,
        "obs": np.arange(STEPS * ENVS * OBS, dtype=np.float32).reshape(STEPS, ENVS, OBS),
        "last_obs": np.zeros((ENVS, OBS), np.float32),
        "truncated_obs": np.ones((1, OBS), np.float32),
        "set_table": np.arange(SETS * SET_SIZE, dtype=np.int64).reshape(SETS, SET_SIZE),
        "set_index": np.array([[0, 1], [2, 1], [2, 1], [2, 1]], np.int32),
        "choice": np.full((STEPS, ENVS), SET_SIZE - 1, np.int64),
        "params": np.zeros((STEPS, ENVS, PARAMS), np.float32),
        "logp": np.full((STEPS, ENVS), -1.5, np.float32),
        "reward": np.zeros((STEPS, ENVS), np.float32),
        "terminated": terminated,
        "truncated": truncated,
    }


def weights_body() -> dict:
    return {"incarnation": INCARNATION, "version": 3, "model_id": MODEL_ID, "env_steps": 96, "final": False, "published_at": 1.0,
            "tensors": {name: np.full(shape, 0.5, dtype) for name, (shape, dtype) in TENSORS.items()}}


def embeddings_body() -> dict:
    split = np.array([0] * 12 + [1] * 4 + [2] * 4, np.int64)
    return {"env": "gridworld", "method": "hvae", "model_id": MODEL_ID, "ids": np.arange(NUM_ACTIONS, dtype=np.int64),
            "vectors": np.ones((NUM_ACTIONS, 2), np.float32), "split": split, "cluster": np.where(split == 0, 1, -1).astype(np.int64)}


def receiver_context() -> Context:
    """What the learner (rollouts) and the actors (weights) know about this run."""
    return Context(num_actions=NUM_ACTIONS, observation_shape=(OBS,), observation_dtype="float32", current_version=3,
                   model_id=MODEL_ID, tensor_shapes=TENSORS, incarnation=INCARNATION, rollout_shape=(STEPS, ENVS))


def valid_messages() -> list[tuple[Schema, dict]]:
    return [(schemas.ROLLOUT, rollout_body()), (schemas.WEIGHTS, weights_body()), (schemas.EMBEDDINGS, embeddings_body()),
            *companion_bodies(rollout_body()).values()]
