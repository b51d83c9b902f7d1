"""The learner's and the embedder's side of the bus, played by a test over a real zenoh session,
so that one service process can be driven through what a learner does (tests/test_actor_resend.py,
tests/test_evaluator_final.py)."""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import zenoh
from rl_helpers import ground_truth_table, policy_for, policy_tensors

from actgen.bus import schemas
from actgen.bus.codec import encode
from actgen.bus.keys import Keys
from actgen.config import RunConfig
from actgen.ppo.weights import PolicyWeights
from actgen.runs import RunDir

ROOT = Path(__file__).resolve().parents[1]
WAIT_SECONDS = 120.0
POLL_SECONDS = 0.02
LEARNER_START = "played-by-the-test"


class PlayedLearner:
    """The learner's and the embedder's side of the bus: their queryables and the learner's token,
    serving the run's ground-truth embeddings and a fresh policy's weights at version 0 (`weights`)."""

    def __init__(self, session: zenoh.Session, run: RunConfig, run_dir: RunDir):
        self.session, self.keys = session, Keys(run_dir.run_id)
        table = ground_truth_table(run)
        self.weights = PolicyWeights(incarnation=LEARNER_START, version=0, model_id=table.model_id, env_steps=0, final=False,
                                     published_at=time.time(), tensors=policy_tensors(policy_for(run, table)))
        self.answers = {self.keys.embeddings: encode(schemas.EMBEDDINGS, table.to_body(run.env)),
                        self.keys.weights: encode(schemas.WEIGHTS, self.weights.to_body())}
        self.queryables = [session.declare_queryable(key, zenoh.handlers.FifoChannel(64)) for key in self.answers]
        self.rollouts = session.declare_subscriber(self.keys.rollouts(), zenoh.handlers.FifoChannel(64))
        self.received: list[bytes] = []
        self.token = self.declare_token()

    def declare_token(self) -> zenoh.LivelinessToken:
        return self.session.liveliness().declare_token(self.keys.alive("learner", "0"))

    def serve(self) -> None:
        """Answer the queries waiting, and take in the rollouts that arrived."""
        for queryable in self.queryables:
            while (query := queryable.try_recv()) is not None:
                key = str(query.key_expr)
                query.reply(key, self.answers[key])
        while (sample := self.rollouts.try_recv()) is not None:
            self.received.append(sample.payload.to_bytes())

    def serve_until(self, condition: Callable[[], bool], what: str, service: subprocess.Popen, exit_allowed: bool = False) -> None:
        """Serve until `condition` holds, failing if it takes WAIT_SECONDS or (unless
        `exit_allowed`) if `service` exits first."""
        deadline = time.monotonic() + WAIT_SECONDS
        while not condition():
            assert exit_allowed or service.poll() is None, f"the service exited ({service.returncode}) before {what}"
            assert time.monotonic() < deadline, f"{what}: not within {WAIT_SECONDS:.0f} s"
            self.serve()
            time.sleep(POLL_SECONDS)

    def serve_until_exit(self, service: subprocess.Popen) -> None:
        self.serve_until(lambda: service.poll() is not None, "the service's exit", service, exit_allowed=True)

    def serve_for(self, seconds: float, service: subprocess.Popen) -> None:
        until = time.monotonic() + seconds
        self.serve_until(lambda: time.monotonic() >= until, f"{seconds:.0f} s to pass", service)

    def serve_final(self, weights: PolicyWeights) -> bytes:
        """From now on answer with `weights` made final (and return them), publishing nothing."""
        final = encode(schemas.WEIGHTS, weights.to_body() | {"final": True, "published_at": time.time()})
        self.answers[self.keys.weights] = final
        return final

    def publish_final(self, weights: PolicyWeights) -> None:
        self.session.put(self.keys.weights, self.serve_final(weights), congestion_control=zenoh.CongestionControl.BLOCK)


@contextmanager
def running_service(name: str, run_dir: RunDir, endpoint: str, log: Path, *args: str) -> Iterator[subprocess.Popen]:
    """`python -m services.<name>` for `run_dir`, connected to `endpoint`, its output in `log`;
    killed on the way out if it still runs."""
    with open(log, "wb") as output:
        service = subprocess.Popen([sys.executable, "-m", f"services.{name}", "--run", str(run_dir.path), "--connect", endpoint, *args],
                                   cwd=ROOT, stdout=output, stderr=subprocess.STDOUT)
    try:
        yield service
    finally:
        if service.poll() is None:
            service.kill()
        service.wait(timeout=30)
