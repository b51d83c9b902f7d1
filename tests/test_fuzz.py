"""Hostile messages (issue 6): the decoder refuses each with the reason it deserves, random damage
never crashes it, and the services of a live run (tests/bus_run.py) count every hostile message
the fuzzer sent them, by reason, while training goes on."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest
from fuzz_bodies import receiver_context, valid_messages

from actgen.bus.codec import Rejected, decode, encode
from actgen.bus.fuzz import hostile_messages

ISSUE_KINDS = {"garbage", "truncated", "oversized", "wrong_schema", "wrong_version", "nan_array", "inf_array"}
"""Kinds the issue asks for on every topic (NaN and infinities where the message has a float array)."""


def reason_of(payload: bytes, schema) -> str | None:
    try:
        decode(payload, schema, receiver_context())
    except Rejected as rejected:
        return rejected.reason
    return None


@pytest.mark.parametrize("schema, body", valid_messages(), ids=lambda value: getattr(value, "name", ""))
def test_every_hostile_message_is_refused_with_its_reason(schema, body):
    assert reason_of(encode(schema, body), schema) is None
    messages = hostile_messages(schema, body, np.random.default_rng(0))
    assert {(m.kind, reason_of(m.payload, schema)) for m in messages} == {(m.kind, m.reason) for m in messages}
    floats = any(value.dtype.kind == "f" and value.size for value in body.values() if isinstance(value, np.ndarray))
    assert ISSUE_KINDS - ({"nan_array", "inf_array"} if not floats else set()) <= {m.kind for m in messages}


def test_the_issues_hostile_cases_of_rollouts_and_weights_are_there():
    kinds = {schema.name: {m.kind for m in hostile_messages(schema, body, np.random.default_rng(0))} for schema, body in valid_messages()}
    assert {"unknown_action_id", "choice_outside_set", "future_version", "partial_rollout", "forged_incarnation"} <= kinds["actgen.rollout"]
    assert {"future_version_forged_start", "final_forged_start", "nan_tensor"} <= kinds["actgen.weights"]


def test_random_damage_is_refused_or_read_never_a_crash():
    """Bytes of valid messages overwritten at random: every result is a Rejected or a valid body."""
    rng = np.random.default_rng(1)
    reasons: Counter[str] = Counter()
    for schema, body in valid_messages():
        valid = encode(schema, body)
        for _ in range(500):
            damaged = bytearray(valid)
            for position in rng.integers(0, len(damaged), size=int(rng.integers(1, 4))):
                damaged[position] = int(rng.integers(256))
            reasons[reason_of(bytes(damaged), schema) or "read"] += 1
    assert sum(reasons.values()) == 500 * len(valid_messages())
    assert reasons["malformed"] > 0 and len(reasons) > 5


RECEIVERS = {
    "learner/0": ["rollouts/fuzzer", "control"],
    "evaluator/0": ["weights", "control"],
    "embedder/0": ["control"],
    "launcher/0": ["metrics/learner/0", "eval/val", "control"],
}
"""The topics each service subscribes to with an inbox that never drops a message."""


def expected(report: dict, topics: list[str]) -> Counter[str]:
    total: Counter[str] = Counter()
    for topic in topics:
        total.update(report["expected"][topic])
    return total


def test_services_count_every_hostile_message_by_reason_and_train_on(shared_run):
    report, after = shared_run.fuzz, shared_run.after_fuzz
    assert {topic.split("/")[0] for topic in report["sent"]} == {"weights", "embeddings", "rollouts", "episodes", "frames", "metrics", "eval", "control"}
    for service, topics in RECEIVERS.items():
        assert Counter(report["counted"].get(service, {})) == expected(report, topics), service
    control, weights = expected(report, ["control"]).total(), expected(report, ["weights"]).total()
    for actor in ("actor/actor-0", "actor/actor-1"):
        # An actor's weights inbox keeps only the latest messages: it counts every control one, at most every weights one.
        assert control <= sum(report["counted"].get(actor, {}).values()) <= control + weights
    assert after["learner_version"] > after["fuzzed_at_version"] + 2, "training stalled after the fuzzing"
    assert "died" not in after["output"] and "stopped answering" not in after["output"]
    learner_versions = [entry["step"] for entry in shared_run.history[("learner", "0")]]
    for actor in ("actor-0", "actor-1"):
        assert max(entry["version"] for entry in shared_run.history[("actor", actor)]) <= max(learner_versions)
