"""An evaluator process against a learner played by the test over a real zenoh session.

The learner serves its final weights from its queryable until the run ends, and publishes them
once. A publication the evaluator did not take in (lost on a link that went down, or refused by
its checks) must not leave it waiting for ever: with no weights due for
`evaluator.weights_refetch_seconds`, it asks the queryable, and final weights found there end the
run as published ones would. Weights that are not final do not.
"""

from __future__ import annotations

import zenoh
from hosts import free_port
from played_learner import PlayedLearner, running_service
from rl_helpers import smoke_config

from actgen.bus import schemas
from actgen.bus.codec import decode
from actgen.bus.session import open_session
from actgen.config import BusConfig
from actgen.ppo.weights import PolicyWeights
from actgen.runs import RunDir

REFETCH_SECONDS = 1.0
FINAL_ENV_STEPS = 4_096


def test_final_weights_only_served_not_published_still_end_the_evaluation(tmp_path):
    run = smoke_config(f"evaluator.weights_refetch_seconds={REFETCH_SECONDS}")
    run_dir = RunDir(tmp_path / "unpublished-final").prepare(run)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with open_session(BusConfig(listen=[endpoint])) as session:
        learner = PlayedLearner(session, run, run_dir)
        reports = session.declare_subscriber(learner.keys.eval("val"), zenoh.handlers.FifoChannel(16))
        validated: list[int] = []

        def validated_version_0() -> bool:
            while (sample := reports.try_recv()) is not None:
                validated.append(decode(sample.payload.to_bytes(), schemas.EVAL)["version"])
            return 0 in validated

        with running_service("evaluator", run_dir, endpoint, tmp_path / "evaluator.log") as evaluator:
            learner.serve_until(validated_version_0, "the validation of version 0", evaluator)
            learner.serve_for(3 * REFETCH_SECONDS, evaluator)
            assert not run_dir.results.exists(), "the evaluator ended on weights that were not final"

            learner.serve_final(PolicyWeights.from_body(learner.weights.to_body() | {"version": 1, "env_steps": FINAL_ENV_STEPS}))
            learner.serve_until_exit(evaluator)
    assert evaluator.returncode == 0, (tmp_path / "evaluator.log").read_text()
    results = run_dir.read_results()
    assert results["env_steps"] == FINAL_ENV_STEPS
    assert results["episodes"] == {split: run.evaluator.final_episodes for split in ("train", "val", "test")}
