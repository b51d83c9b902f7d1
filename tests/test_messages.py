"""The message types own their bus bodies: each one, made by the component that sends it, comes
back equal, field for field, from `to_body`, `encode`, `decode` and `from_body`."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest

from actgen.bus import schemas
from actgen.bus.codec import Schema, decode, encode
from actgen.embedding.table import EmbeddingTable
from actgen.policy.evaluate import EvalReport, EvalResult
from actgen.ppo.rollout import EpisodeReport, Rollout
from actgen.ppo.weights import PolicyWeights
from rl_helpers import LEARNER_START, Actor, ground_truth_table, policy_for, policy_tensors, smoke_config


@pytest.fixture(scope="module")
def sent() -> dict[str, Any]:
    run = smoke_config()
    table = ground_truth_table(run)
    rollout, episodes = Actor(run, table).collect(version=3, incarnation=LEARNER_START)
    assert rollout.truncated.any() and episodes, "the rollout must hold truncations and finished episodes"
    weights = PolicyWeights(LEARNER_START, 3, table.model_id, 2048, True, 1.75e9, policy_tensors(policy_for(run, table)))
    return {"table": table, "rollout": rollout, "episode": EpisodeReport("actor-1", 3, episodes[0]), "weights": weights}


def through_the_bus(schema: Schema, body: dict[str, Any]) -> dict[str, Any]:
    return decode(encode(schema, body), schema)


def assert_same(received: Any, sent: Any, where: str = "message") -> None:
    """Equal values of the same types: arrays of the same dtype and shape, dataclasses field by field."""
    assert type(received) is type(sent), where
    if isinstance(sent, np.ndarray):
        assert (received.dtype, received.shape) == (sent.dtype, sent.shape), where
        np.testing.assert_array_equal(received, sent, err_msg=where)
    elif dataclasses.is_dataclass(sent):
        for field in dataclasses.fields(sent):
            assert_same(getattr(received, field.name), getattr(sent, field.name), f"{where}.{field.name}")
    elif isinstance(sent, dict):
        assert received.keys() == sent.keys(), where
        for key in sent:
            assert_same(received[key], sent[key], f"{where}[{key!r}]")
    else:
        assert received == sent, where


def test_an_embedding_table_round_trips_and_names_its_env(sent):
    body = through_the_bus(schemas.EMBEDDINGS, sent["table"].to_body("gridworld"))
    assert body["env"] == "gridworld"
    assert_same(EmbeddingTable.from_body(body), sent["table"])


def test_a_rollout_round_trips_with_the_learner_start_it_belongs_to(sent):
    received = Rollout.from_body(through_the_bus(schemas.ROLLOUT, sent["rollout"].to_body()))
    assert received.incarnation == LEARNER_START
    assert_same(received, sent["rollout"])


def test_an_episode_report_round_trips_with_its_actor_and_version(sent):
    received = EpisodeReport.from_body(through_the_bus(schemas.EPISODE, sent["episode"].to_body()))
    assert (received.actor, received.version) == ("actor-1", 3)
    assert_same(received, sent["episode"])


def test_policy_weights_round_trip_with_every_tensor(sent):
    received = PolicyWeights.from_body(through_the_bus(schemas.WEIGHTS, sent["weights"].to_body()))
    assert received.final and received.tensors.keys() == sent["weights"].tensors.keys()
    assert_same(received, sent["weights"])



def test_an_eval_report_round_trips_with_the_evaluation_it_reports():
    result = EvalResult(episodes=64, score=0.25, ci95=0.1, episode_return=0.2, low=0.16, high=0.37, interval="wilson")
    sent = EvalReport.of("val", "validation", 12, "success", result)
    received = EvalReport.from_body(through_the_bus(schemas.EVAL, sent.to_body()))
    assert (received.split, received.version, received.score, received.episodes) == ("val", 12, 0.25, 64)
    assert_same(received, sent)
