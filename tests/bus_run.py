"""A distributed run under test: deploy/local.sh's launcher as a child process, watched over its bus.

The fault tests (test_faults.py) and the fuzzer's bus test (test_fuzz.py) share one smoke run, to
pay for its processes once: the `shared_run` fixture starts it, lets the fuzzer loose on it as
soon as it trains and records what the services counted, then hands it to the fault tests.
Waits have generous limits but nothing asserts on how long anything took.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest
import zenoh

from actgen.bus import schemas
from actgen.bus.codec import Rejected, decode
from actgen.bus.keys import Keys
from actgen.runs import RunDir

ROOT = Path(__file__).resolve().parents[1]
WAIT_SECONDS = 240.0
"""The longest any wait lasts before the test gives up (a loaded 2-core machine is slow)."""
POLL_SECONDS = 0.05

SHARED_RUN_OVERRIDES = (
    "embedding.method=ground_truth",  # the embedder is not what these tests train
    "ppo.total_env_steps=100000000",  # the tests end the run with a `finish` on the control key
    "learner.checkpoint_every=1",
    "actor.rollouts_ahead=1",  # as in the local presets: with one actor hung, the other alone fills each batch
    "bus.lease_ms=1000",  # a stopped process loses its liveliness token after a second
    "supervision.backoff_seconds=0.5",
    "supervision.absence_grace_seconds=3",
    "evaluator.every_versions=1000000",
)


class RunUnderTest:
    """deploy/local.sh's launcher as a child process (in its own process group), and a bus
    session of the test's own on the launcher's router (metrics by service, liveliness tokens).
    `finish` goes through deploy/control.sh, as a user's would."""

    def __init__(self, run_dir: Path, overrides: tuple[str, ...], preset: str = "smoke", options: tuple[str, ...] = ("--quiet",)):
        self.run_dir = RunDir(run_dir)
        self.keys = Keys(self.run_dir.run_id)
        self.output_file = run_dir.parent / f"{run_dir.name}.launcher.out"
        command = [sys.executable, "-m", "services.launch", "--preset", preset, "--run", str(run_dir), *options]
        command += [part for override in overrides for part in ("--set", override)]
        with open(self.output_file, "wb") as output:
            self.launcher = subprocess.Popen(command, cwd=ROOT, stdout=output, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                             start_new_session=True, env=os.environ | {"PYTHONUNBUFFERED": "1"})
        self.session: zenoh.Session | None = None
        self.history: dict[tuple[str, str], list[dict[str, float]]] = {}
        self.endpoint = self._wait_for_endpoint()
        config = zenoh.Config()
        config.insert_json5("mode", '"client"')
        config.insert_json5("connect/endpoints", json.dumps([self.endpoint]))
        config.insert_json5("scouting/multicast/enabled", "false")
        self.session = zenoh.open(config)
        self.metrics = self.session.declare_subscriber(self.keys.metrics(), zenoh.handlers.FifoChannel(100_000))
        self.tokens = self.session.liveliness().declare_subscriber(self.keys.alive(), zenoh.handlers.FifoChannel(4096), history=True)
        self.alive: set[tuple[str, str]] = set()
        """(service, instance) of every liveliness token on the bus."""

    def _wait_for_endpoint(self) -> str:
        found = self.wait_for(lambda: re.search(r"bus router at (\S+),", self.output()), "the launcher's router")
        return found.group(1)

    def output(self) -> str:
        """What the launcher printed so far."""
        return self.output_file.read_text(errors="replace")

    def settle(self, condition: Callable[[], bool], timeout: float = WAIT_SECONDS) -> bool:
        """Collect metrics until `condition` holds or `timeout` passes (never fails): whether it held."""
        deadline = time.monotonic() + timeout
        while not condition() and time.monotonic() < deadline and self.launcher.poll() is None:
            time.sleep(POLL_SECONDS)
            self.collect()
        return condition()

    def wait_for(self, condition: Callable[[], object], what: str, timeout: float = WAIT_SECONDS) -> object:
        """Poll `condition` (metrics are collected in between) until it returns something true."""
        deadline = time.monotonic() + timeout
        while True:
            self.collect()
            value = condition()
            if value:
                return value
            if self.launcher.poll() is not None and not condition():
                pytest.fail(f"the launcher exited ({self.launcher.returncode}) while waiting for {what}:\n{self.output()[-3000:]}")
            if time.monotonic() > deadline:
                pytest.fail(f"no {what} after {timeout:.0f} s; launcher output:\n{self.output()[-3000:]}")
            time.sleep(POLL_SECONDS)

    def collect(self) -> None:
        if self.session is None:
            return
        while (token := self.tokens.try_recv()) is not None:
            service, instance = str(token.key_expr).split("/")[-2:]
            (self.alive.add if token.kind == zenoh.SampleKind.PUT else self.alive.discard)((service, instance))
        while (sample := self.metrics.try_recv()) is not None:
            try:
                body = decode(sample.payload.to_bytes(), schemas.METRICS)
            except Rejected:  # the fuzzer's
                continue
            entry = body["values"] | {"step": float(body["step"]), "time": float(body["time"])}
            self.history.setdefault((body["service"], body["instance"]), []).append(entry)

    def seen(self, service: str, instance: str = "0") -> int:
        """How many metrics messages of a service have arrived so far."""
        self.collect()
        return len(self.history.get((service, instance), []))

    def since(self, service: str, instance: str, start: int) -> list[dict[str, float]]:
        """The metrics of a service from its `start`-th message on."""
        return self.history.get((service, instance), [])[start:]

    def latest(self, service: str, instance: str = "0") -> dict[str, float]:
        """The latest metrics of one service (empty before it published any)."""
        return (self.history.get((service, instance)) or [{}])[-1]

    def rejected(self, service: str, instance: str = "0") -> dict[str, int]:
        """The rejection counts by reason a service last published."""
        return {key.removeprefix("rejected/"): int(value) for key, value in self.latest(service, instance).items() if key.startswith("rejected/")}

    def learner_version(self) -> int:
        return int(self.latest("learner").get("step", -1))

    def pid(self, service: str, instance: str = "0") -> int:
        """The process id of a running service (a child of the launcher)."""
        def find() -> int | None:
            for child in child_processes(self.launcher.pid):
                words = command_line(child)
                if f"services.{service}" in words and words[words.index("--instance") + 1] == instance:
                    return child
            return None
        return int(self.wait_for(find, f"the {service} {instance} process"))

    def finish(self) -> int:
        """End training now, as a user does (deploy/control.sh finish), and wait for the run to
        complete: the launcher's exit status."""
        control = subprocess.run([sys.executable, "-m", "services.control", "finish", "--run", str(self.run_dir)], cwd=ROOT,
                                 capture_output=True, text=True, timeout=WAIT_SECONDS)
        assert control.returncode == 0, control.stdout + control.stderr
        try:
            return self.launcher.wait(timeout=WAIT_SECONDS)
        except subprocess.TimeoutExpired:
            pytest.fail(f"the run did not complete after a finish:\n{self.output()[-3000:]}")

    def close(self) -> None:
        if self.session is not None:
            self.session.close()
            self.session = None
        if self.launcher.poll() is None:
            os.killpg(self.launcher.pid, signal.SIGTERM)
            try:
                self.launcher.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(self.launcher.pid, signal.SIGKILL)
                self.launcher.wait()


def child_processes(pid: int) -> list[int]:
    try:
        return [int(child) for child in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        return []


def command_line(pid: int) -> list[str]:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace").split("\0")
    except OSError:
        return []


def run_fuzzer(run: RunUnderTest, report: Path, oversized_limit_mib: float) -> dict:
    """tools/fuzz_bus.py against the run, as a process of its own: its report."""
    command = [sys.executable, str(ROOT / "tools" / "fuzz_bus.py"), "--connect", run.endpoint, "--run-id", run.keys.run_id,
               "--report", str(report), "--oversized-limit-mib", str(oversized_limit_mib), "--quiet-seconds", "5"]
    done = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=WAIT_SECONDS)
    assert done.returncode == 0, done.stderr
    return json.loads(report.read_text())


SERVICES = (("embedder", "0"), ("learner", "0"), ("actor", "actor-0"), ("actor", "actor-1"), ("evaluator", "0"))


@pytest.fixture(scope="session")
def shared_run(tmp_path_factory: pytest.TempPathFactory):
    """A distributed smoke run, fuzzed as soon as every service was at work. `run.fuzz` is the
    fuzzer's report (with what each service counted); `run.after_fuzz` has what the launcher
    printed meanwhile, and the learner's version when the fuzzer started and once it had updated
    twice more."""
    base = tmp_path_factory.mktemp("shared-run")
    run = RunUnderTest(base / "run", SHARED_RUN_OVERRIDES)
    try:
        run.wait_for(lambda: run.learner_version() >= 1 and all(run.latest(*service) for service in SERVICES), "every service at work")
        fuzzed_at, printed = run.learner_version(), len(run.output())
        run.fuzz = run_fuzzer(run, base / "fuzz.json", oversized_limit_mib=2)
        run.settle(lambda: run.learner_version() > fuzzed_at + 2)
        run.after_fuzz = {"output": run.output()[printed:], "fuzzed_at_version": fuzzed_at, "learner_version": run.learner_version()}
        yield run
    finally:
        run.close()
