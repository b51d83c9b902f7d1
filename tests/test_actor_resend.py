"""An actor process against a learner played by the test over a real zenoh session (issue 20).

A rollout on its way to the learner is lost when a link or the router goes down, and zenoh does
not tell the sender. With one rollout per version (the local presets), the actor would then wait
for newer weights and the learner for that rollout, for ever: so when the learner's liveliness
token goes and comes back within the same learner start, still at the version of the actor's last
rollout, the actor sends that rollout again (the learner drops a copy it already has:
test_learner.py). Without such a return it sends nothing twice. And final weights of the current
version (what a `finish` publishes) end the actor.
"""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import zenoh
from hosts import free_port
from rl_helpers import ground_truth_table, policy_for, policy_tensors, smoke_config

from actgen.bus import schemas
from actgen.bus.codec import encode
from actgen.bus.keys import Keys
from actgen.bus.session import open_session
from actgen.config import BusConfig
from actgen.ppo.weights import PolicyWeights
from actgen.runs import RunDir

ROOT = Path(__file__).resolve().parents[1]
WAIT_SECONDS = 120.0
POLL_SECONDS = 0.02
LEARNER_START = "played-by-the-test"


class PlayedLearner:
    """The learner's and the embedder's side of the bus: their queryables and the learner's token."""

    def __init__(self, session: zenoh.Session, keys: Keys, embeddings: bytes, weights: PolicyWeights):
        self.session, self.keys = session, keys
        self.answers = {keys.embeddings: embeddings, keys.weights: encode(schemas.WEIGHTS, weights.to_body())}
        self.queryables = [session.declare_queryable(key, zenoh.handlers.FifoChannel(64)) for key in self.answers]
        self.rollouts = session.declare_subscriber(keys.rollouts(), zenoh.handlers.FifoChannel(64))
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

    def serve_until(self, condition: Callable[[], bool], what: str, actor: subprocess.Popen) -> None:
        deadline = time.monotonic() + WAIT_SECONDS
        while not condition():
            assert actor.poll() is None or what == "the actor's exit", f"the actor exited ({actor.returncode}) before {what}"
            assert time.monotonic() < deadline, f"no {what} after {WAIT_SECONDS:.0f} s"
            self.serve()
            time.sleep(POLL_SECONDS)

    def serve_for(self, seconds: float, actor: subprocess.Popen) -> None:
        until = time.monotonic() + seconds
        self.serve_until(lambda: time.monotonic() >= until, f"{seconds:.0f} s to pass", actor)

    def publish_final(self, weights: PolicyWeights) -> None:
        final = encode(schemas.WEIGHTS, weights.to_body() | {"final": True, "published_at": time.time()})
        self.answers[self.keys.weights] = final
        self.session.put(self.keys.weights, final, congestion_control=zenoh.CongestionControl.BLOCK)


def test_an_actor_resends_its_last_rollout_only_when_the_learner_comes_back_and_ends_on_final_weights(tmp_path):
    run = smoke_config("actor.actors=1", "actor.rollouts_ahead=1")  # as the local presets
    run_dir = RunDir(tmp_path / "resend").prepare(run)
    table = ground_truth_table(run)
    weights = PolicyWeights(incarnation=LEARNER_START, version=0, model_id=table.model_id, env_steps=0, final=False,
                            published_at=time.time(), tensors=policy_tensors(policy_for(run, table)))
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with open_session(BusConfig(listen=[endpoint])) as session:
        learner = PlayedLearner(session, Keys(run_dir.run_id), encode(schemas.EMBEDDINGS, table.to_body(run.env)), weights)
        with open(tmp_path / "actor.log", "wb") as log:
            actor = subprocess.Popen([sys.executable, "-m", "services.actor", "--run", str(run_dir.path), "--instance", "actor-0",
                                      "--connect", endpoint], cwd=ROOT, stdout=log, stderr=subprocess.STDOUT)
        try:
            learner.serve_until(lambda: len(learner.received) >= 1, "a rollout", actor)
            learner.serve_for(3 * run.actor.weights_refetch_seconds, actor)
            assert len(learner.received) == 1, "the actor sent a rollout again with the learner there all along"

            learner.token.undeclare()
            learner.serve_for(1.0, actor)
            learner.token = learner.declare_token()
            learner.serve_until(lambda: len(learner.received) >= 2, "the rollout sent again", actor)
            assert learner.received[1] == learner.received[0]

            learner.publish_final(weights)
            learner.serve_until(lambda: actor.poll() is not None, "the actor's exit", actor)
        finally:
            if actor.poll() is None:
                actor.kill()
            actor.wait(timeout=30)
    assert actor.returncode == 0, (tmp_path / "actor.log").read_text()
    assert "sent the last rollout (version 0) again" in (tmp_path / "actor.log").read_text()
