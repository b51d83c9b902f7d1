"""The recording library on its own: JSON forms and their schemas, MCAP files (rotation, latched
topics, the config, invalid messages), salvage of an unfinished file, and the view's projection."""

from __future__ import annotations

import json
import shutil
import socket

import jsonschema
import numpy as np
import pytest
import rerun as rr
from mcap.reader import make_reader

from actgen.bus import schemas
from actgen.bus.codec import Rejected, encode
from actgen.config import load_config
from actgen.errors import UserError
from actgen.record import reader
from actgen.record.channels import ALIVE, channel_of
from actgen.record.jsonform import from_json, json_schema, to_json
from actgen.record.output import start_viewer
from actgen.record.view import Projection, RunView
from actgen.record.writer import RunRecorder
from actgen.runs import RunDir

RUN = "unit"
ACTIONS = 8


def embeddings_payload() -> bytes:
    split = np.array([0, 0, 0, 0, 1, 1, 2, 2])
    cluster = np.where(split == 0, np.arange(ACTIONS) % 2, -1)
    vectors = np.arange(ACTIONS * 3, dtype=np.float32).reshape(ACTIONS, 3)
    return encode(schemas.EMBEDDINGS, {"env": "gridworld", "method": "ground_truth", "model_id": "m1", "ids": np.arange(ACTIONS),
                                       "vectors": vectors, "split": split, "cluster": cluster})


def metrics_body(step: int) -> dict:
    return {"service": "learner", "instance": "0", "step": step, "time": 1.7e9 + step, "values": {"loss": 0.5 / (step + 1), "entropy": 3.0}}


def episode_body(index: int) -> dict:
    return {"actor": "actor-0", "version": index // 10, "env_index": index % 4, "episode_return": 0.1 * index, "score": float(index % 2),
            "length": 5 + index % 7, "action_set": np.arange(index, index + 5)}


def eval_body() -> dict:
    return {"split": "test", "phase": "final", "version": 3, "metric": "success", "episodes": 64, "score": 0.25, "ci95": 0.1, "episode_return": 0.4}


JSON_MESSAGES = [
    (schemas.METRICS, metrics_body(7)),
    (schemas.EPISODE, episode_body(12)),
    (schemas.EVAL, eval_body()),
    (schemas.CONTROL, {"command": "stop", "reason": "run finished"}),
    (ALIVE, {"service": "actor", "instance": "actor-1", "alive": False}),
]


@pytest.mark.parametrize("schema, body", JSON_MESSAGES, ids=[schema.name for schema, _ in JSON_MESSAGES])
def test_json_form_fits_its_json_schema_and_reads_back_to_the_same_body(schema, body):
    data = to_json(schema, body)
    jsonschema.validate(json.loads(data), json_schema(schema))
    back = from_json(schema, data)
    assert back.keys() == body.keys()
    for name, value in body.items():
        np.testing.assert_array_equal(back[name], value)
        if isinstance(value, np.ndarray):
            assert back[name].dtype == np.int64


def test_json_schema_and_reader_both_refuse_what_the_codec_refuses():
    fields = json.loads(to_json(schemas.EVAL, eval_body()))
    fields["split"] = "holdout"
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(fields, json_schema(schemas.EVAL))
    with pytest.raises(Rejected, match="out_of_range"):
        from_json(schemas.EVAL, json.dumps(fields).encode())
    fields = json.loads(to_json(schemas.EPISODE, episode_body(3)))
    fields["action_set"] = [1, "two"]
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(fields, json_schema(schemas.EPISODE))
    with pytest.raises(Rejected, match="bad_array"):
        from_json(schemas.EPISODE, json.dumps(fields).encode())
    fields["action_set"] = [1.5, 2.0]  # ids are integers: no silent rounding
    with pytest.raises(Rejected, match="bad_array"):
        from_json(schemas.EPISODE, json.dumps(fields).encode())


def new_recorder(tmp_path, *overrides: str) -> tuple[RunRecorder, object]:
    run = load_config("gridworld", "smoke", list(overrides))
    return RunRecorder(RunDir(tmp_path).record_dir(), RUN, run.to_json(), run.record), run


def test_rotated_files_each_stand_alone_and_together_hold_every_message_once(tmp_path):
    recorder, run = new_recorder(tmp_path, "record.segment_mb=0.02", "record.chunk_kb=4", "record.compression=none")
    recorder.record("embeddings", embeddings_payload(), 100)
    for step in range(400):
        recorder.record("metrics/learner/0", encode(schemas.METRICS, metrics_body(step)), 1_000 + step)
    recorder.close()
    files = reader.recording_files([RunDir(tmp_path).record_dir()])
    assert len(files) >= 3 and files == recorder.finished
    for path in files:
        with open(path, "rb") as stream:
            summary = make_reader(stream).get_summary()
        topics = {channel.topic for channel in summary.channels.values()}
        assert "embeddings" in topics  # latched: repeated at the head of every file
        assert reader.read_config(path) == run
    messages = list(reader.read_messages(files))
    assert [m.topic for m in messages] == ["embeddings"] + ["metrics/learner/0"] * 400
    assert [m.body()["step"] for m in messages[1:]] == list(range(400))
    assert reader.message_count(files) == 401 + len(files) - 1


def test_invalid_messages_are_rejected_and_never_written(tmp_path):
    recorder, _ = new_recorder(tmp_path)
    good = encode(schemas.METRICS, metrics_body(1))
    recorder.record("metrics/learner/0", good, 1)
    cases = [("metrics/learner/0", good[:-3], "malformed"), ("metrics/learner", good, "unknown_topic"),
             ("weights", good, "wrong_schema"), ("telemetry/x", good, "unknown_topic")]
    for topic, payload, reason in cases:
        with pytest.raises(Rejected) as rejected:
            recorder.record(topic, payload, 2)
        assert rejected.value.reason == reason
    recorder.close()
    messages = list(reader.read_messages(recorder.finished))
    assert [(m.topic, m.body()["step"]) for m in messages] == [("metrics/learner/0", 1)]


def test_a_file_never_finished_is_refused_and_its_complete_chunks_salvaged(tmp_path):
    recorder, _ = new_recorder(tmp_path, "record.chunk_kb=4")
    payloads = [to_json(schemas.EPISODE, episode_body(i)) for i in range(300)]
    for i in range(300):
        recorder.record("episodes/actor-0", encode(schemas.EPISODE, episode_body(i)), 10 + i)
    crashed = shutil.copy(recorder.current_path, tmp_path / "crashed.mcap.partial")  # as a SIGKILL leaves it
    with pytest.raises(UserError, match="actgen salvage"):
        reader.recording_files([crashed])
    report = reader.salvage(crashed)
    assert report.output == tmp_path / "crashed.mcap" and report.stopped_by == "the end of the file"
    recovered = list(reader.read_messages([report.output]))
    assert [m.data for m in recovered] == payloads[: len(recovered)]  # a prefix, byte for byte
    # what is lost fits in the open chunk: 4 KiB of messages (each at least its data plus 31 bytes)
    assert 0 < 300 - len(recovered) <= 4 * 1024 // (min(map(len, payloads)) + 31) + 1
    with pytest.raises(UserError, match="nothing to salvage"):
        reader.salvage(report.output)


def test_projection_of_points_on_a_line_is_the_distance_along_it():
    direction = np.array([1.0, 2.0, 2.0]) / 3.0
    steps = np.array([-2.0, -1.0, 0.0, 1.0, 2.0])
    vectors = np.array([5.0, -1.0, 3.0]) + steps[:, None] * direction
    projection = Projection.fit(vectors)
    assert projection.explained[0] == pytest.approx(1.0)
    points = projection(vectors)
    np.testing.assert_allclose(np.abs(points[:, 0]), np.abs(steps), atol=1e-6)
    np.testing.assert_allclose(points[:, 1], 0.0, atol=1e-6)
    assert np.sign(points[0, 0]) == -np.sign(points[-1, 0])


def test_the_view_keeps_at_most_frames_per_second_of_each_actor(tmp_path, monkeypatch):
    monkeypatch.delenv("RERUN", raising=False)  # scripts/test.sh turns rerun off; this test needs it on
    stream = rr.RecordingStream("actgen-test")
    stream.save(RunDir(tmp_path).view)
    view = RunView(stream, frames_per_second=4.0)
    frame = {"actor": "actor-0", "version": 0, "env_index": 0, "image": np.zeros((9, 9, 3), np.uint8),
             "action_set": np.arange(5), "choice": 2, "params": np.zeros(0, np.float32)}
    for tenth in range(10):  # 0.0 s to 0.9 s: kept at 0.0, 0.3, 0.6 and 0.9 (0.25 s apart at least)
        view.add("frames/actor-0", {**frame, "step": tenth}, tenth * 100_000_000)
    view.add("frames/actor-1", {**frame, "actor": "actor-1", "step": 0}, 50_000_000)
    stream.disconnect()
    assert view.received["frames"] == 10 + 1
    assert view.actors == ["actor-0", "actor-1"]
    assert view.frames_shown == {"actor-0": 4, "actor-1": 1}


def test_a_viewer_already_listening_is_used_not_started_again(monkeypatch):
    def no_second_viewer(*args, **kwargs):
        raise AssertionError(f"started a viewer: {args}")

    monkeypatch.setattr("actgen.record.output.subprocess.Popen", no_second_viewer)
    with socket.socket() as viewer:
        viewer.bind(("127.0.0.1", 0))
        viewer.listen()
        port = viewer.getsockname()[1]
        assert start_viewer(port) == f"rerun+http://127.0.0.1:{port}/proxy"


def test_channel_of_names_the_schema_of_every_topic_of_the_contract():
    assert channel_of("rollouts/actor-3").schema is schemas.ROLLOUT
    assert channel_of("metrics/evaluator/0").encoding == "json"
    assert channel_of("weights").latched and not channel_of("frames/actor-0").latched
    for topic in ("rollouts", "metrics/learner", "eval/val/extra", "frames//"):
        with pytest.raises(Rejected):
            channel_of(topic)
