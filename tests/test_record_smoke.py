"""A real run recorded and viewed: a distributed smoke run (every service its own process, over
zenoh on loopback) with the recorder and the viewer on; its MCAP read back and checked against
what the run did, replayed to .rrd through the viewer's code, and its weights evaluated again."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections import Counter, defaultdict
from pathlib import Path

import jsonschema
import msgpack
import numpy as np
import pytest
from mcap.reader import make_reader
from rerun.chunk import RrdReader

from actgen.cli import main as actgen
from actgen.record import reader
from actgen.record.replay import recorded_policy
from actgen.runs import RunDir

ACTORS = ("actor-0", "actor-1")
# One rollout per actor and version: an update takes two rollouts, so each version waits for both
# actors, and a slow-starting actor-1 still has every topic of its own in this short run. Four
# updates, not one: with the faster learner, a one-update run once ended with no embedder metrics
# recorded (a clean-clone run, 2026-12-18; the embedder publishes them every 2 s, and its first
# may go out before the recorder's subscription reaches its session; not confirmed).
SMOKE = ["--preset", "smoke", "--quiet", "--set", "embedding.method=ground_truth", "--set", "ppo.total_env_steps=4096",
         "--set", "actor.rollouts_ahead=1", "--set", "evaluator.val_episodes=16", "--set", "evaluator.final_episodes=16",
         "--set", "actor.frame_every=16", "--set", "record.spawn_viewer=false"]
RERUN = str(Path(sys.executable).with_name("rerun"))


def rerun_on() -> dict[str, str]:
    """The environment with rerun logging on (scripts/test.sh turns it off)."""
    return {name: value for name, value in os.environ.items() if name != "RERUN"}


def run(*command: str, timeout: float = 240) -> subprocess.CompletedProcess:
    return subprocess.run(command, capture_output=True, text=True, timeout=timeout, env=rerun_on())


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory) -> RunDir:
    run_dir = RunDir(tmp_path_factory.mktemp("recorded") / "smoke")
    result = run(sys.executable, "-m", "services.launch", "--run", str(run_dir), *SMOKE)
    assert result.returncode == 0, result.stdout + result.stderr
    return run_dir


@pytest.fixture(scope="module")
def messages(smoke_run) -> list[reader.RecordedMessage]:
    return list(reader.read_messages(reader.recording_files([smoke_run.record_dir()])))


def expected_topics() -> set[str]:
    services = [("embedder", "0"), ("learner", "0"), ("evaluator", "0"), ("recorder", "0"), ("viewer", "0")]
    services += [("actor", actor) for actor in ACTORS]
    topics = {"embeddings", "weights", "control", "eval/val", "eval/test", "eval/train", "alive/launcher/0"}
    topics |= {f"{kind}/{actor}" for kind in ("rollouts", "episodes", "frames") for actor in ACTORS}
    topics |= {f"metrics/{service}/{instance}" for service, instance in services}
    topics |= {f"alive/{service}/{instance}" for service, instance in services}
    return topics


def test_the_recording_holds_every_topic_of_the_run_and_passes_rerun_mcap_check(smoke_run, messages):
    files = sorted(smoke_run.record_dir().iterdir())
    assert [path.suffix for path in files] == [".mcap"]  # finished: no .partial left
    with open(files[0], "rb") as stream:
        summary = make_reader(stream).get_summary()
    topics = {channel.topic for channel in summary.channels.values()}
    assert topics == expected_topics()
    assert {m.topic for m in messages} == topics
    check = run(RERUN, "mcap", "check", str(files[0]), timeout=60)
    assert check.returncode == 0, check.stdout + check.stderr
    assert sum(line.startswith("ok ") for line in check.stdout.splitlines()) == len(topics)
    assert reader.read_config(files[0]) == smoke_run.read_config()


def test_the_recording_holds_the_whole_run(smoke_run, messages):
    results = smoke_run.read_results()
    bodies = defaultdict(list)
    for message in messages:
        bodies[message.topic].append(message.body())
    weights = bodies["weights"]
    assert [w["version"] for w in weights] == list(range(len(weights)))  # every version, once, in order
    assert weights[-1]["final"] and not any(w["final"] for w in weights[:-1])
    assert weights[-1]["env_steps"] == results["env_steps"]
    for actor in ACTORS:  # every rollout each actor sent (they block rather than drop)
        assert [r["sequence"] for r in bodies[f"rollouts/{actor}"]] == list(range(len(bodies[f"rollouts/{actor}"])))
    for split in ("train", "val", "test"):
        final = [e for e in bodies[f"eval/{split}"] if e["phase"] == "final"]
        assert len(final) == 1 and final[0]["version"] == results["best_version"]
        assert round(final[0]["score"], 4) == results["score"][split] and final[0]["episodes"] == results["episodes"][split]
    assert [c["command"] for c in bodies["control"]] == ["stop"]
    # the recorder outlived the rest: every other service's token came and went before it stopped
    liveliness = [(m.topic, json.loads(m.data)["alive"]) for m in messages if m.topic.startswith("alive/")]
    for topic in expected_topics():
        if topic.startswith("alive/") and topic not in ("alive/recorder/0", "alive/viewer/0", "alive/launcher/0"):
            assert [alive for name, alive in liveliness if name == topic] == [True, False], topic


def test_json_channels_fit_their_registered_json_schema(smoke_run, messages):
    with open(next(smoke_run.record_dir().iterdir()), "rb") as stream:
        summary = make_reader(stream).get_summary()
    schema_of = {channel.topic: json.loads(summary.schemas[channel.schema_id].data) for channel in summary.channels.values()}
    validators = {topic: jsonschema.Draft202012Validator(schema) for topic, schema in schema_of.items()}
    encodings = Counter()
    for message in messages:
        encodings[message.encoding] += 1
        if message.encoding == "json":
            validators[message.topic].validate(json.loads(message.data))
        else:  # msgpack as it came off the bus
            assert msgpack.unpackb(message.data)["schema"] == schema_of[message.topic]["properties"]["schema"]["const"]
    assert encodings["json"] > 0 and encodings["msgpack"] > 0


def rrd_entity_paths(path: Path) -> set[str]:
    return {str(chunk.entity_path) for chunk in RrdReader(str(path)).stream()}


def test_replay_gives_a_verified_rrd_with_the_views_of_the_live_viewer(smoke_run, tmp_path, monkeypatch, capsys):
    monkeypatch.delenv("RERUN", raising=False)  # scripts/test.sh turns rerun off
    rrd = tmp_path / "replay.rrd"
    assert actgen(["replay", str(smoke_run.record_dir()), "--rrd", str(rrd), "--quiet"]) == 0
    assert f"into {rrd}" in capsys.readouterr().out
    for path in (rrd, smoke_run.view):
        verified = run(RERUN, "rrd", "verify", str(path), timeout=60)
        assert verified.returncode == 0, verified.stdout + verified.stderr
    paths = rrd_entity_paths(rrd)
    curves = {f"/curves/{metric}/learner/0" for metric in ("loss", "policy_loss", "value_loss", "entropy", "lag_mean", "steps_per_second")}
    curves |= {f"/curves/{metric}/actor/{actor}" for metric in ("episode_return", "score", "steps_per_second") for actor in ACTORS}
    frames = {f"/frames/{actor}/{part}" for actor in ACTORS for part in ("image", "action")}
    embedding = {"/embedding/by_split", "/embedding/by_cluster", "/embedding/info"} | {f"/embedding/choices/{actor}" for actor in ACTORS}
    evaluation = {f"/eval/{split}/score" for split in ("train", "val", "test")} | {"/eval/final", "/eval/summary"}
    assert curves | frames | embedding | evaluation <= paths
    assert paths == rrd_entity_paths(smoke_run.view)  # live and replay: one code path


def test_recorded_weights_are_the_checkpointed_ones_and_evaluate_from_the_recording(smoke_run, capsys):
    files = reader.recording_files([smoke_run.record_dir()])
    best_version, best = smoke_run.load_best_weights()
    policy = recorded_policy(files, best_version)
    assert policy.tensors.keys() == best.keys()
    for name, tensor in best.items():
        np.testing.assert_array_equal(policy.tensors[name], tensor)
    assert policy.table.model_id == json.loads(smoke_run.embedding_quality.read_text())["model_id"]
    assert actgen(["eval", "--from-mcap", str(files[0]), "--version", str(best_version), "--split", "test", "--episodes", "16"]) == 0
    printed = capsys.readouterr().out
    assert f"test (recorded weights, version {best_version}): " in printed and "over 16 episodes" in printed
