"""How large a run's messages can be, so that its bus refuses anything larger at the transport.

The schemas' own limits (`actgen.bus.schemas`) are for every run: weights may be 512 MiB. A run
knows better: its policy's tensors, its actors' rollout shapes and its action table fix the size
of everything it sends. A session that takes in messages up to the schemas' limit lets one hostile
512 MiB message hold the router's links for seconds, and when a reliable (blocking) push waits
longer than zenoh's `wait_before_close` (5 s), zenoh closes that transport and what was queued on
it is lost (docs/reliability.md). Bounded by the run's own largest message, the transport drops
such a message before it is assembled.
"""

from __future__ import annotations

import numpy as np
import torch

from actgen.bus import schemas
from actgen.bus.codec import encode
from actgen.config import BusConfig, RunConfig
from actgen.envs.spec import EnvSpec
from actgen.envs.suite import get_suite
from actgen.policy.baselines import Policy
from actgen.policy.build import make_policy

HEADROOM = 2.0
"""The transport takes messages up to this multiple of the run's largest one."""
LARGE_SCHEMAS = (schemas.WEIGHTS, schemas.ROLLOUT, schemas.EMBEDDINGS)
"""The schemas whose size depends on the run; the others are small whatever the run."""
SMALL_MESSAGE_BYTES = max(schema.max_bytes for schema in schemas.ALL if schema not in LARGE_SCHEMAS)
ENVELOPE_BYTES = 2**20
"""Room for a message's envelope and zenoh's own headers, over HEADROOM times the largest body."""
ID_BYTES = np.dtype(np.int64).itemsize


def embedding_dim(run: RunConfig) -> int:
    """The width of the run's action embeddings."""
    if run.embedding.method == "ground_truth":
        return int(get_suite(run.env).ground_truth_features(run).shape[1])
    return run.embedding.action_dim


def weights_bytes(policy: Policy) -> int:
    """The encoded size of the weights message of `policy`."""
    tensors = {name: tensor.detach().numpy() for name, tensor in policy.state_dict().items()}
    body = {"incarnation": "0" * 32, "version": 2**62, "model_id": "0" * 64, "env_steps": 2**62, "final": False,
            "published_at": 0.0, "tensors": tensors}
    return len(encode(schemas.WEIGHTS, body))


def rollout_bytes(run: RunConfig, spec: EnvSpec, param_width: int) -> int:
    """An upper bound on an actor's rollout: as if every step ended an episode (a new set each) by truncation."""
    steps, envs = run.ppo.rollout_steps, run.actor.envs_per_actor
    space = spec.observation_space
    observation = int(np.prod(space.shape)) * space.dtype.itemsize
    observations = (2 * steps + 1) * envs * observation
    sets = (steps + 1) * envs * spec.set_size * ID_BYTES
    per_step = np.dtype(np.int32).itemsize + ID_BYTES + 4 * param_width + 4 + 4 + 1 + 1
    return observations + sets + steps * envs * per_step


def embeddings_bytes(num_actions: int, dim: int) -> int:
    """The size, near enough, of an embeddings message: ids, vectors, split, cluster."""
    return num_actions * (3 * ID_BYTES + 4 * dim)


def largest_message_bytes(run: RunConfig) -> int:
    """The largest message any service of `run` sends (each kind at most what its schema takes)."""
    suite = get_suite(run.env)
    spec, dim = suite.spec(run), embedding_dim(run)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # a small policy's initialisation is slower on many threads of a busy machine
    try:
        policy = make_policy(run, spec, dim)
    finally:
        torch.set_num_threads(threads)
    sizes = [
        (weights_bytes(policy), schemas.WEIGHTS),
        (rollout_bytes(run, spec, max(spec.head.param_dim, policy.param_width)), schemas.ROLLOUT),
        (embeddings_bytes(suite.num_actions, dim), schemas.EMBEDDINGS),
    ]
    return max(SMALL_MESSAGE_BYTES, *(min(size, schema.max_bytes) for size, schema in sizes))


def transport_limit_mib(run: RunConfig) -> float:
    """The transport's limit for `run`: its own setting, or HEADROOM times its largest message (at
    most the largest that any schema takes)."""
    if run.bus.max_message_mib is not None:
        return run.bus.max_message_mib
    largest_allowed = max(schema.max_bytes for schema in schemas.ALL)
    return (min(HEADROOM * largest_message_bytes(run), largest_allowed) + ENVELOPE_BYTES) / 2**20


def bus_for(run: RunConfig) -> BusConfig:
    """`run.bus` with the transport's limit set for this run (`transport_limit_mib`)."""
    return run.bus.model_copy(update={"max_message_mib": transport_limit_mib(run)})
