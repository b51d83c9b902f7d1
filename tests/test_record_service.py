"""The recorder process on a real zenoh bus: SIGTERM finishes its file with every message in it;
SIGKILL loses at most the open chunk, and `actgen salvage` recovers the rest."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh
from mcap.exceptions import McapError
from mcap.reader import make_reader

from actgen.bus import schemas
from actgen.bus.codec import decode, encode
from actgen.bus.keys import Keys
from actgen.bus.session import open_session
from actgen.cli import main as actgen
from actgen.config import BusConfig, load_config
from actgen.errors import UserError
from actgen.record import reader
from actgen.record.jsonform import to_json
from actgen.runs import RunDir
from services.launch.launcher import free_loopback_port

EPISODES = 1500
CHUNK_KB = 16
MESSAGE_RECORD_OVERHEAD = 31
"""Bytes of an MCAP message record besides its data: opcode, length, channel, sequence, two times."""
RERUN = str(Path(sys.executable).with_name("rerun"))


def episode(index: int) -> dict:
    return {"actor": "actor-0", "version": index // 100, "env_index": index % 4, "episode_return": index / 10, "score": float(index % 2),
            "length": 1 + index % 50, "action_set": np.arange(index % 97, index % 97 + 20)}


def wait_for(condition, what: str, timeout: float = 90.0):
    deadline = time.monotonic() + timeout
    while (value := condition()) is None:
        assert time.monotonic() < deadline, f"no {what} after {timeout} s"
        time.sleep(0.05)
    return value


class RecorderUnderTest:
    """A recorder process of a fresh run, on a router of the test's own."""

    def __init__(self, tmp_path: Path, port: int):
        config = load_config("gridworld", "smoke", [f"record.chunk_kb={CHUNK_KB}", "record.flush_seconds=3600"])
        self.run_dir = RunDir(tmp_path / "run").prepare(config)
        self.keys = Keys(self.run_dir.run_id)
        self.endpoint = f"tcp/127.0.0.1:{port}"
        self.process: subprocess.Popen | None = None

    def start(self, session: zenoh.Session) -> None:
        self.metrics = session.declare_subscriber(self.keys.metrics("recorder", "0"), zenoh.handlers.RingChannel(8))
        self.process = subprocess.Popen([sys.executable, "-m", "services.recorder", "--run", str(self.run_dir), "--connect", self.endpoint],
                                        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        wait_for(self.latest_metrics, "first metrics from the recorder")

    def latest_metrics(self) -> dict | None:
        latest = None
        while (sample := self.metrics.try_recv()) is not None:
            latest = decode(sample.payload.to_bytes(), schemas.METRICS)["values"]
        return latest

    def wait_until_recorded(self, at_least: int) -> None:
        wait_for(lambda: True if (m := self.latest_metrics()) and m.get("recorded/episodes", 0) >= at_least else None,
                 f"{at_least} episodes recorded")

    def stop(self, signum: int) -> None:
        self.process.send_signal(signum)
        self.process.wait(timeout=30)


@pytest.fixture
def bus(tmp_path):
    port = free_loopback_port()
    router = BusConfig(mode="router", listen=[f"tcp/127.0.0.1:{port}"], connect=[], multicast_scouting=False)
    with open_session(router) as session:
        recorder = RecorderUnderTest(tmp_path, port)
        try:
            yield session, recorder
        finally:
            if recorder.process is not None and recorder.process.poll() is None:
                recorder.process.kill()
                recorder.process.wait()


def publish_episodes(session: zenoh.Session, keys: Keys) -> list[bytes]:
    publisher = session.declare_publisher(keys.episodes("actor-0"), congestion_control=zenoh.CongestionControl.BLOCK)
    for index in range(EPISODES):
        publisher.put(encode(schemas.EPISODE, episode(index)))
    return [to_json(schemas.EPISODE, decode(encode(schemas.EPISODE, episode(index)), schemas.EPISODE)) for index in range(EPISODES)]


def recorded_episodes(path: Path) -> list[bytes]:
    return [m.data for m in reader.read_messages([path]) if m.topic == "episodes/actor-0"]


def record_then_stop(bus, signum: int) -> tuple[RecorderUnderTest, list[bytes]]:
    """Start a recorder, publish the episodes, wait until it has them all, then signal it; what was sent."""
    session, recorder = bus
    recorder.start(session)
    sent = publish_episodes(session, recorder.keys)
    recorder.wait_until_recorded(EPISODES)
    recorder.stop(signum)
    return recorder, sent


def test_sigterm_finishes_the_file_with_every_message(bus):
    recorder, sent = record_then_stop(bus, signal.SIGTERM)
    errors = recorder.process.stderr.read().decode()
    assert recorder.process.returncode == 0, errors
    assert "left unfinished" not in errors  # its own open file is not an earlier recorder's
    files = list(recorder.run_dir.record_dir().iterdir())
    assert [path.name for path in files] == [f"{recorder.keys.run_id}.0000.mcap"]
    assert recorded_episodes(files[0]) == sent


def test_sigkill_loses_at_most_the_open_chunk_and_salvage_recovers_the_rest(bus, capsys):
    recorder, sent = record_then_stop(bus, signal.SIGKILL)
    partial = recorder.run_dir.record_dir() / f"{recorder.keys.run_id}.0000.mcap.partial"
    assert sorted(recorder.run_dir.record_dir().iterdir()) == [partial]
    with open(partial, "rb") as stream, pytest.raises(McapError):  # an unfinished file has no index to read
        list(make_reader(stream).iter_messages())
    with pytest.raises(UserError, match="actgen salvage"):
        reader.recording_files([partial])

    assert actgen(["salvage", str(partial)]) == 0
    output = partial.with_name(partial.name.removesuffix(".partial"))
    assert f"into {output}" in capsys.readouterr().out
    recovered = recorded_episodes(output)
    assert recovered == sent[: len(recovered)]  # the first ones, byte for byte, none skipped
    open_chunk_capacity = CHUNK_KB * 1024 // (min(map(len, sent)) + MESSAGE_RECORD_OVERHEAD) + 1
    assert len(sent) - len(recovered) <= open_chunk_capacity
    assert len(recovered) >= EPISODES - open_chunk_capacity
    assert reader.read_config(output).record.chunk_kb == CHUNK_KB
    check = subprocess.run([RERUN, "mcap", "check", str(output)], capture_output=True, text=True, timeout=60)
    assert check.returncode == 0, check.stdout + check.stderr
