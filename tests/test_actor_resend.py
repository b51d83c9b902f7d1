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

from hosts import free_port
from played_learner import PlayedLearner, running_service
from rl_helpers import smoke_config

from actgen.bus.session import open_session
from actgen.config import BusConfig
from actgen.runs import RunDir


def test_an_actor_resends_its_last_rollout_only_when_the_learner_comes_back_and_ends_on_final_weights(tmp_path):
    run = smoke_config("actor.actors=1", "actor.rollouts_ahead=1")  # as the local presets
    run_dir = RunDir(tmp_path / "resend").prepare(run)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with open_session(BusConfig(listen=[endpoint])) as session:
        learner = PlayedLearner(session, run, run_dir)
        with running_service("actor", run_dir, endpoint, tmp_path / "actor.log", "--instance", "actor-0") as actor:
            learner.serve_until(lambda: len(learner.received) >= 1, "a rollout", actor)
            learner.serve_for(3 * run.actor.weights_refetch_seconds, actor)
            assert len(learner.received) == 1, "the actor sent a rollout again with the learner there all along"

            learner.token.undeclare()
            learner.serve_for(1.0, actor)
            learner.token = learner.declare_token()
            learner.serve_until(lambda: len(learner.received) >= 2, "the rollout sent again", actor)
            assert learner.received[1] == learner.received[0]

            learner.publish_final(learner.weights)
            learner.serve_until_exit(actor)
    assert actor.returncode == 0, (tmp_path / "actor.log").read_text()
    assert "sent the last rollout (version 0) again" in (tmp_path / "actor.log").read_text()
