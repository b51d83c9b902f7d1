"""The bus codec: every schema round-trips realistic messages; whatever does not fit is rejected with
the right reason; and no damaged payload makes `decode` raise anything but `Rejected`."""

from __future__ import annotations

import math
import time

import msgpack
import numpy as np
import pytest
import torch

from actgen.bus import schemas
from actgen.bus.codec import Context, Rejected, RejectionCounter, decode, encode
from actgen.policy.utility import PolicyOutput, sample_actions
from actgen.ppo.rollout import EpisodeReport
from actgen.ppo.weights import PolicyWeights
from rl_helpers import LEARNER_START, Actor, ground_truth_table, policy_for, policy_tensors, smoke_config

NUM_ACTIONS = 1024


@pytest.fixture(scope="module")
def bodies() -> dict[str, dict]:
    """A realistic body of every schema, made by the components that send them."""
    run = smoke_config()
    table = ground_truth_table(run)
    actor = Actor(run, table)
    rollout, episodes = actor.collect(version=3)
    assert rollout.truncated.any() and len(episodes) > 0, "the rollout must hold truncations and finished episodes"
    image = actor.env.render(0)
    return {
        "actgen.embeddings": table.to_body("gridworld"),
        "actgen.weights": PolicyWeights(LEARNER_START, 3, table.model_id, 2048, False, time.time(), policy_tensors(policy_for(run, table))).to_body(),
        "actgen.rollout": rollout.to_body(),
        "actgen.episode": EpisodeReport("actor-0", 3, episodes[0]).to_body(),
        "actgen.frame": {"actor": "actor-0", "version": 3, "env_index": 0, "step": 256, "image": image,
                         "action_set": rollout.set_table[0], "choice": 4, "params": np.zeros(0, np.float32)},
        "actgen.metrics": {"service": "learner", "instance": "0", "step": 3, "time": time.time(),
                           "values": {"loss": 0.25, "steps_per_second": 1500.0, "dropped/stale": 2}},
        "actgen.eval": {"split": "test", "phase": "final", "version": 3, "metric": "success", "episodes": 1000,
                        "score": 0.75, "ci95": 0.027, "episode_return": 0.6},
        "actgen.control": {"command": "stop", "reason": "run finished"},
    }


SCHEMAS = {schema.name: schema for schema in schemas.ALL}


def payload(bodies: dict, name: str, **changes) -> bytes:
    return encode(SCHEMAS[name], {**bodies[name], **changes})


def reason(data: bytes, name: str, context: Context | None = None) -> str:
    with pytest.raises(Rejected) as caught:
        decode(data, SCHEMAS[name], context)
    return caught.value.reason


def raw_message(bodies: dict, name: str) -> dict:
    """A valid message as the msgpack map on the wire, to damage by hand."""
    return msgpack.unpackb(payload(bodies, name), raw=False)


def pack(message: dict) -> bytes:
    return msgpack.packb(message, use_bin_type=True)


def test_the_fixture_covers_every_schema(bodies):
    assert set(bodies) == set(SCHEMAS)


@pytest.mark.parametrize("name", [schema.name for schema in schemas.ALL])
def test_every_schema_round_trips(bodies, name):
    body = bodies[name]
    decoded = decode(payload(bodies, name), SCHEMAS[name], Context(num_actions=NUM_ACTIONS))
    assert decoded.keys() == body.keys()
    for field, value in body.items():
        if isinstance(value, np.ndarray):
            assert decoded[field].dtype == value.dtype and decoded[field].shape == value.shape
            np.testing.assert_array_equal(decoded[field], value)
        elif isinstance(value, dict):
            assert decoded[field].keys() == value.keys()
            for key in value:
                np.testing.assert_array_equal(decoded[field][key], value[key])
        else:
            assert decoded[field] == value


def test_arrays_are_decoded_without_a_copy_and_read_only(bodies):
    decoded = decode(payload(bodies, "actgen.rollout"), schemas.ROLLOUT)
    assert not decoded["obs"].flags.writeable and not decoded["obs"].flags.owndata


def test_uint8_observations_travel_as_one_byte_each(bodies):
    obs = bodies["actgen.rollout"]["obs"]
    wire = raw_message(bodies, "actgen.rollout")["body"]["obs"]
    assert obs.dtype == np.uint8
    assert wire["dtype"] == "|u1" and wire["shape"] == list(obs.shape) and len(wire["data"]) == obs.size


def test_truncated_and_non_msgpack_payloads_are_malformed(bodies):
    data = payload(bodies, "actgen.rollout")
    assert reason(data[: len(data) // 2], "actgen.rollout") == "malformed"
    assert reason(data[:1], "actgen.rollout") == "malformed"
    assert reason(b"", "actgen.rollout") == "malformed"
    assert reason(b"\xc1 not msgpack", "actgen.rollout") == "malformed"
    assert reason(data + b"\x00", "actgen.rollout") == "malformed"  # trailing bytes
    assert reason(pack([1, 2, 3]), "actgen.rollout") == "malformed"
    version = SCHEMAS["actgen.rollout"].version
    assert reason(pack({"schema": "actgen.rollout", "version": version}), "actgen.rollout") == "malformed"
    assert reason(pack({"schema": "actgen.rollout", "version": version, "body": [1]}), "actgen.rollout") == "malformed"


def test_another_schema_or_version_is_rejected(bodies):
    assert reason(payload(bodies, "actgen.episode"), "actgen.rollout") == "wrong_schema"
    message = raw_message(bodies, "actgen.rollout")
    message["version"] = SCHEMAS["actgen.rollout"].version + 1
    assert reason(pack(message), "actgen.rollout") == "wrong_version"


def test_missing_and_unknown_fields_are_rejected(bodies):
    message = raw_message(bodies, "actgen.episode")
    del message["body"]["score"]
    assert reason(pack(message), "actgen.episode") == "missing_field"
    message = raw_message(bodies, "actgen.episode")
    message["body"]["colour"] = "red"
    assert reason(pack(message), "actgen.episode") == "unknown_field"
    with pytest.raises(ValueError):
        encode(schemas.EPISODE, {**bodies["actgen.episode"], "colour": "red"})


def test_wrong_types_and_dtypes_are_rejected(bodies):
    rollout = bodies["actgen.rollout"]
    assert reason(payload(bodies, "actgen.rollout", obs=rollout["obs"].astype(np.float64)), "actgen.rollout") == "bad_dtype"
    assert reason(payload(bodies, "actgen.rollout", choice=rollout["choice"].astype(np.int32)), "actgen.rollout") == "bad_dtype"
    assert reason(payload(bodies, "actgen.rollout", version=True), "actgen.rollout") == "bad_type"
    assert reason(payload(bodies, "actgen.rollout", version="3"), "actgen.rollout") == "bad_type"
    assert reason(payload(bodies, "actgen.weights", final=1), "actgen.weights") == "bad_type"
    message = raw_message(bodies, "actgen.rollout")
    message["body"]["reward"] = [0.0, 1.0]
    assert reason(pack(message), "actgen.rollout") == "bad_type"
    message["body"]["reward"] = {**message["body"]["obs"], "dtype": "O"}
    assert reason(pack(message), "actgen.rollout") == "bad_dtype"
    message["body"]["reward"] = {**message["body"]["obs"], "dtype": "not a dtype"}
    assert reason(pack(message), "actgen.rollout") == "bad_dtype"


def test_bad_shapes_and_inconsistent_named_dimensions_are_rejected(bodies):
    rollout = bodies["actgen.rollout"]
    steps, envs = rollout["reward"].shape
    assert reason(payload(bodies, "actgen.rollout", reward=rollout["reward"][:, 0]), "actgen.rollout") == "bad_shape"
    # T is the rollout's length everywhere: a reward one step short disagrees with the observations
    assert reason(payload(bodies, "actgen.rollout", reward=rollout["reward"][:-1]), "actgen.rollout") == "bad_shape"
    # N: the last observation of one env fewer
    assert reason(payload(bodies, "actgen.rollout", last_obs=rollout["last_obs"][:-1]), "actgen.rollout") == "bad_shape"
    # the trailing (observation) dimensions must agree between obs, last_obs and truncated_obs
    assert reason(payload(bodies, "actgen.rollout", last_obs=rollout["last_obs"][:, :-1]), "actgen.rollout") == "bad_shape"
    assert reason(payload(bodies, "actgen.frame", image=np.zeros((8, 8, 4), np.uint8)), "actgen.frame") == "bad_shape"
    message = raw_message(bodies, "actgen.rollout")
    message["body"]["reward"]["shape"] = [steps, envs + 1]  # the bytes no longer fill the shape
    assert reason(pack(message), "actgen.rollout") == "bad_array"
    message["body"]["reward"]["shape"] = [steps, -envs]
    assert reason(pack(message), "actgen.rollout") == "bad_shape"


def test_shapes_numpy_cannot_hold_are_rejected(bodies):
    """Wildcard dimensions (observations, weight tensors) accept any rank, but not one numpy
    cannot build: more than 64 dimensions, or a size that overflows."""
    message = raw_message(bodies, "actgen.weights")
    tensor = next(iter(message["body"]["tensors"]))
    message["body"]["tensors"][tensor] = {"dtype": "<f4", "shape": [1] * 65, "data": b"\x00" * 4}
    assert reason(pack(message), "actgen.weights") == "bad_shape"
    message["body"]["tensors"][tensor] = {"dtype": "<f4", "shape": [2**62, 0, 2**62], "data": b""}
    assert reason(pack(message), "actgen.weights") == "bad_shape"


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_values_are_rejected(bodies, bad):
    reward = bodies["actgen.rollout"]["reward"].copy()
    reward[1, 0] = bad
    assert reason(payload(bodies, "actgen.rollout", reward=reward), "actgen.rollout") == "non_finite"
    assert reason(payload(bodies, "actgen.eval", score=bad), "actgen.eval") == "non_finite"
    assert reason(payload(bodies, "actgen.metrics", values={"loss": bad}), "actgen.metrics") == "non_finite"
    tensors = dict(bodies["actgen.weights"]["tensors"])
    name = next(iter(tensors))
    tensors[name] = np.full_like(tensors[name], bad)
    assert reason(payload(bodies, "actgen.weights", tensors=tensors), "actgen.weights") == "non_finite"


def test_values_outside_their_ranges_are_rejected(bodies):
    rollout = bodies["actgen.rollout"]
    params = np.full((*rollout["choice"].shape, 2), 1.5, np.float32)
    assert reason(payload(bodies, "actgen.rollout", params=params), "actgen.rollout") == "out_of_range"
    assert reason(payload(bodies, "actgen.rollout", sequence=-1), "actgen.rollout") == "out_of_range"
    assert reason(payload(bodies, "actgen.eval", split="training"), "actgen.eval") == "out_of_range"
    assert reason(payload(bodies, "actgen.control", command="reboot"), "actgen.control") == "out_of_range"
    assert reason(payload(bodies, "actgen.episode", actor="a" * 129), "actgen.episode") == "out_of_range"
    both = rollout["truncated"].copy()
    terminated = rollout["terminated"] | both
    assert reason(payload(bodies, "actgen.rollout", terminated=terminated), "actgen.rollout") == "out_of_range"


def test_action_ids_outside_the_env_are_rejected_with_a_context(bodies):
    context = Context(num_actions=NUM_ACTIONS)
    table = bodies["actgen.rollout"]["set_table"].copy()
    table[0, 0] = NUM_ACTIONS
    data = payload(bodies, "actgen.rollout", set_table=table)
    assert decode(data, schemas.ROLLOUT)["set_table"][0, 0] == NUM_ACTIONS  # no context: nothing to check against
    assert reason(data, "actgen.rollout", context) == "unknown_action"
    assert reason(payload(bodies, "actgen.episode", action_set=np.array([-1, 3])), "actgen.episode", context) == "unknown_action"
    assert reason(payload(bodies, "actgen.embeddings"), "actgen.embeddings", Context(num_actions=512)) == "unknown_action"


def test_rollouts_inconsistent_with_themselves_are_rejected(bodies):
    rollout = bodies["actgen.rollout"]
    set_size = rollout["set_table"].shape[1]
    set_index = rollout["set_index"].copy()
    set_index[0, 0] = len(rollout["set_table"])
    assert reason(payload(bodies, "actgen.rollout", set_index=set_index), "actgen.rollout") == "out_of_range"
    choice = rollout["choice"].copy()
    choice[0, 0] = set_size + 1
    assert reason(payload(bodies, "actgen.rollout", choice=choice), "actgen.rollout") == "unknown_action"
    assert reason(payload(bodies, "actgen.rollout", truncated_obs=rollout["truncated_obs"][1:]), "actgen.rollout") == "bad_shape"


def test_a_stop_choice_is_valid_only_where_the_env_has_one(bodies):
    """Choice K (one past a set of K) is the stop of stop-choice envs; anywhere else the learner
    would index past the set's logits."""
    rollout = bodies["actgen.rollout"]
    set_size = rollout["set_table"].shape[1]
    choice = rollout["choice"].copy()
    choice[0, 0] = set_size
    stop = payload(bodies, "actgen.rollout", choice=choice)
    assert reason(stop, "actgen.rollout", Context(stop_choice=False)) == "unknown_action"
    assert decode(stop, schemas.ROLLOUT, Context(stop_choice=True))["choice"][0, 0] == set_size
    choice[0, 0] = set_size + 1
    assert reason(payload(bodies, "actgen.rollout", choice=choice), "actgen.rollout", Context(stop_choice=True)) == "unknown_action"


def test_a_rollout_may_hold_only_training_actions_in_sets_of_the_runs_size(bodies):
    """A misconfigured or foreign actor must not train the policy on validation or test actions."""
    rollout = bodies["actgen.rollout"]
    data = payload(bodies, "actgen.rollout")
    num_actions = int(rollout["set_table"].max()) + 2
    allowed = np.ones(num_actions, dtype=bool)
    set_size = rollout["set_table"].shape[1]
    assert decode(data, schemas.ROLLOUT, Context(allowed_actions=allowed, set_size=set_size))["set_table"].shape[1] == set_size
    allowed[rollout["set_table"][-1, -1]] = False
    assert reason(data, "actgen.rollout", Context(allowed_actions=allowed)) == "untrained_action"
    assert reason(data, "actgen.rollout", Context(set_size=set_size + 1)) == "wrong_set_size"


def test_action_parameters_must_have_the_envs_length(bodies):
    rollout = bodies["actgen.rollout"]
    params = np.zeros((*rollout["choice"].shape, 2), np.float32)
    data = payload(bodies, "actgen.rollout", params=params)
    assert reason(data, "actgen.rollout", Context(param_dim=0)) == "bad_shape"
    assert decode(data, schemas.ROLLOUT, Context(param_dim=2))["params"].shape[2] == 2


def test_rollouts_must_fit_the_learner(bodies):
    rollout = bodies["actgen.rollout"]
    data = payload(bodies, "actgen.rollout")
    assert reason(data, "actgen.rollout", Context(current_version=2)) == "future_version"
    assert decode(data, schemas.ROLLOUT, Context(current_version=3))["version"] == 3
    assert reason(data, "actgen.rollout", Context(model_id="0123456789abcdef")) == "wrong_model"
    assert reason(data, "actgen.rollout", Context(observation_shape=(80,))) == "bad_shape"
    assert reason(data, "actgen.rollout", Context(observation_dtype="float32")) == "bad_dtype"
    assert decode(data, schemas.ROLLOUT, Context(observation_shape=rollout["obs"].shape[2:], observation_dtype="uint8"))


def test_weights_must_fit_the_receivers_policy(bodies):
    weights = bodies["actgen.weights"]
    data = payload(bodies, "actgen.weights")
    shapes = {name: (array.shape, array.dtype.name) for name, array in weights["tensors"].items()}
    assert {dtype for _, dtype in shapes.values()} == {"float32", "float64"}  # parameters, normaliser statistics
    assert decode(data, schemas.WEIGHTS, Context(model_id=weights["model_id"], tensor_shapes=shapes, current_version=3))
    assert reason(data, "actgen.weights", Context(model_id="0123456789abcdef")) == "wrong_model"
    assert reason(data, "actgen.weights", Context(current_version=4)) == "stale_version"
    assert reason(data, "actgen.weights", Context(tensor_shapes={**shapes, "extra.weight": ((1,), "float32")})) == "bad_tensors"
    name = next(iter(shapes))
    shape, dtype = shapes[name]
    assert reason(data, "actgen.weights", Context(tensor_shapes={**shapes, name: ((*shape, 1), dtype)})) == "bad_tensors"
    other_dtype = "float64" if dtype == "float32" else "float32"
    assert reason(data, "actgen.weights", Context(tensor_shapes={**shapes, name: (shape, other_dtype)})) == "bad_tensors"


def test_embeddings_must_cover_every_action_once_with_clusters_on_training_actions(bodies):
    body = bodies["actgen.embeddings"]
    assert reason(payload(bodies, "actgen.embeddings", ids=body["ids"][::-1].copy()), "actgen.embeddings") == "bad_ids"
    cluster = body["cluster"].copy()
    cluster[np.flatnonzero(body["split"] != 0)[0]] = 3
    assert reason(payload(bodies, "actgen.embeddings", cluster=cluster), "actgen.embeddings") == "out_of_range"
    split = body["split"].copy()
    split[0] = 3
    assert reason(payload(bodies, "actgen.embeddings", split=split), "actgen.embeddings") == "out_of_range"


def test_oversized_payloads_are_rejected_before_they_are_parsed(bodies):
    long_set = np.arange(200_000, dtype=np.int64) % NUM_ACTIONS  # 1.6 MB, over the episode's 1 MiB
    assert reason(payload(bodies, "actgen.episode", action_set=long_set), "actgen.episode") == "oversized"
    assert reason(b"\x00" * (schemas.CONTROL.max_bytes + 1), "actgen.control") == "oversized"


def test_parameterised_rollouts_with_a_confident_policy_are_accepted(bodies):
    """The log-probability of a continuous action is a log-density, which is positive wherever the
    density exceeds one: a confident Beta over placements gives logp > 0."""
    rollout = bodies["actgen.rollout"]
    steps, envs = rollout["choice"].shape
    logits = torch.zeros(steps * envs, rollout["set_table"].shape[1])
    logits[:, 0] = 30.0  # a sure choice: its log-probability is about 0
    concentration = torch.full((steps * envs, 2), 50.0)
    output = PolicyOutput(logits, torch.zeros(steps * envs), torch.distributions.Beta(concentration, concentration))
    choice, params, logp = sample_actions(output, np.random.default_rng(0))
    assert (logp > 0).mean() > 0.5
    data = payload(bodies, "actgen.rollout", choice=choice.reshape(steps, envs), params=params.reshape(steps, envs, 2),
                   logp=logp.reshape(steps, envs))
    np.testing.assert_array_equal(decode(data, schemas.ROLLOUT)["logp"], logp.reshape(steps, envs))


def test_rejections_are_counted_by_reason():
    counter = RejectionCounter("learner/0")
    for reason_name in ("malformed", "malformed", "stale_version"):
        counter.add(Rejected(reason_name, "test"), "actgen/run/rollouts/actor-0")
    assert counter.metrics() == {"rejected/malformed": 2.0, "rejected/stale_version": 1.0}


STRANGE_VALUES = [
    None, True, -1, 0, 2**63 - 1, -(2**63), 2**64 - 1, 1.5, math.nan, math.inf, "", "x" * 300, b"", b"\x00" * 7, [], [1, [2]], {},
    {1: 2}, msgpack.ExtType(5, b"abc"), msgpack.Timestamp(0),
    {"dtype": "<f4", "shape": [1] * 65, "data": b"\x00" * 4},
    {"dtype": "<f4", "shape": [2**62, 0, 2**62], "data": b""},
    {"dtype": "<f4", "shape": [2**63, 0], "data": b""},
    {"dtype": [["a", "<f4"]], "shape": [1], "data": b"\x00" * 4},
    {"dtype": "(2,)f4", "shape": [1], "data": b"\x00" * 8},
    {"dtype": "<U1", "shape": [1], "data": b"\x00" * 4},
    {"dtype": "<f4", "shape": [-1], "data": b""},
    {"dtype": "<f4", "shape": [True], "data": b"\x00" * 4},
    {"dtype": "<f4", "shape": 3, "data": b"\x00" * 12},
    {"dtype": "<i8", "shape": [], "data": b"\x00" * 8},
    {"dtype": "|b1", "shape": [2], "data": b"\x01\x00"},
    {"dtype": "<f4", "shape": [1], "data": "text"},
    {"dtype": None, "shape": [1], "data": b"\x00" * 4},
]


def paths(value, prefix=()):
    """Every path into a nested map/list, the value at it included."""
    yield prefix
    if isinstance(value, dict):
        for key, inner in value.items():
            yield from paths(inner, (*prefix, key))
    elif isinstance(value, list):
        for index, inner in enumerate(value):
            yield from paths(inner, (*prefix, index))


def replaced(message, path, new):
    if not path:
        return new
    copy = dict(message) if isinstance(message, dict) else list(message)
    copy[path[0]] = replaced(message[path[0]], path[1:], new)
    return copy


def decodes_or_rejects(data: bytes, name: str) -> bool:
    """Whether `data` decodes (True) or is rejected (False); anything else propagates."""
    try:
        decode(data, SCHEMAS[name], Context(num_actions=NUM_ACTIONS, current_version=3))
    except Rejected:
        return False
    return True


@pytest.mark.parametrize("name", [schema.name for schema in schemas.ALL])
def test_no_damaged_message_raises_anything_but_rejected(bodies, name):
    rng = np.random.default_rng(0)
    message = raw_message(bodies, name)
    where = [path for path in paths(message) if not (len(path) > 3 and path[-2] == "data")]
    rejected = 0
    for _ in range(300):
        path = where[rng.integers(len(where))]
        new = STRANGE_VALUES[rng.integers(len(STRANGE_VALUES))]
        rejected += not decodes_or_rejects(pack(replaced(message, path, new)), name)
    data = bytearray(pack(message))
    for _ in range(300):
        damaged = bytearray(data)
        for position in rng.integers(len(damaged), size=rng.integers(1, 4)):
            damaged[position] = rng.integers(256)
        cut = rng.integers(len(damaged) + 1) if rng.random() < 0.3 else len(damaged)
        rejected += not decodes_or_rejects(bytes(damaged[:cut]), name)
    assert rejected > 100
