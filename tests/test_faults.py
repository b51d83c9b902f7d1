"""Faults a distributed run survives (issue 6), injected one after another into the shared smoke run
of tests/bus_run.py (after the fuzzer had its go): an actor killed mid-rollout, the embedder
killed, an actor hung by SIGSTOP, the learner killed. Then the run completes, with only whole
rollouts trained on, and the launcher says what it restarted. The supervisor's back-off, limit
and exit statuses are checked on small processes of their own."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from bus_run import ROOT, WAIT_SECONDS

from actgen.bus.node import Node
from actgen.bus.session import open_session
from actgen.config import BusConfig, SupervisionConfig
from services.launch.supervise import RunFailed, ServiceProcess, Supervisor

ROLLOUT_ENV_STEPS = 64 * 4
"""Steps in one rollout of the smoke preset: 64 steps of 4 envs."""


def fault_an_actor(run, actor: str, signum: int, notice: str) -> tuple[int, dict]:
    """Send `signum` to an actor, then wait for the launcher's `notice`, for an update the learner
    made with the other actor alone, and for the actor's restart and its first rollout after it:
    (the learner's version at the fault, the metrics of that rollout)."""
    learner_seen, printed = run.seen("learner"), len(run.output())
    version = run.learner_version()
    os.kill(run.pid("actor", actor), signum)
    run.wait_for(lambda: notice in run.output()[printed:], f"the launcher's notice that {notice}")
    run.wait_for(lambda: any(e["live_actors"] == 1 and e["step"] > version for e in run.since("learner", "0", learner_seen)),
                 "an update with one live actor")
    run.wait_for(lambda: f"{actor} restarted" in run.output()[printed:], f"{actor}'s restart")
    actor_seen = run.seen("actor", actor)
    rejoined = run.wait_for(lambda: run.since("actor", actor, actor_seen), f"a rollout of the restarted {actor}")
    return version, rejoined[0]


def test_actor_killed_mid_rollout_the_learner_goes_on_and_the_actor_rejoins(shared_run):
    run = shared_run
    rejected_before = run.rejected("learner")
    # The learner hears of the death through liveliness and updates on the other actor's rollouts.
    version_at_kill, rejoined = fault_an_actor(run, "actor-0", signal.SIGKILL, "actor-0 died (killed by SIGKILL)")
    # Back with the current weights, not version 0, and its rollouts count.
    assert rejoined["version"] >= version_at_kill
    version = run.learner_version()
    run.wait_for(lambda: run.learner_version() > version + 2, "updates after the actor rejoined")
    assert run.rejected("learner") == rejected_before, "the learner refused something after the kill (a partial rollout?)"


def test_embedder_restarted_serves_the_same_embeddings(shared_run):
    run = shared_run
    saved = run.run_dir.embeddings.read_bytes()
    log = run.run_dir.log("embedder")
    served = served_models(log)
    rejected_before = run.rejected("learner")
    os.kill(run.pid("embedder"), signal.SIGKILL)
    run.wait_for(lambda: "embedder restarted" in run.output(), "the embedder's restart")
    run.wait_for(lambda: len(served_models(log)) > len(served), "the restarted embedder's embeddings")
    assert run.run_dir.embeddings.read_bytes() == saved
    assert len(set(served_models(log))) == 1
    version = run.learner_version()
    run.wait_for(lambda: run.learner_version() > version + 2, "updates after the embedder's restart")
    assert run.rejected("learner") == rejected_before


def served_models(log: Path) -> list[str]:
    """The model id of the embeddings each start of the embedder served, from its log."""
    return re.findall(r"embeddings (?:built|loaded from \S+) \(model (\w+)\)", log.read_text())


def test_hung_actor_is_noticed_within_the_lease_and_never_waited_for(shared_run):
    # Its liveliness token expires after one lease: the learner goes on with actor-0 alone, and
    # the launcher, once the token has stayed away, kills it and starts it again.
    version_at_stop, rejoined = fault_an_actor(shared_run, "actor-1", signal.SIGSTOP, "actor-1 stopped answering")
    assert rejoined["version"] >= version_at_stop


def test_learner_killed_resumes_from_its_checkpoint_and_the_actors_follow(shared_run):
    run = shared_run
    assert run.run_dir.learner_checkpoint.exists()
    version_at_kill = run.learner_version()
    os.kill(run.pid("learner"), signal.SIGKILL)
    run.wait_for(lambda: "learner restarted" in run.output(), "the learner's restart")
    learner_seen = run.seen("learner")
    actors_seen = {actor: run.seen("actor", actor) for actor in ("actor-0", "actor-1")}
    log = run.run_dir.log("learner")
    resumed = run.wait_for(lambda: re.search(r"resumed from .* at version (\d+), (\d+) env steps", log.read_text()), "the resume line")
    version, env_steps = int(resumed.group(1)), int(resumed.group(2))
    assert version >= version_at_kill >= 1  # checkpointed at every version, before its weights went out
    first = run.wait_for(lambda: run.since("learner", "0", learner_seen), "an update of the new learner start")[0]
    assert first["step"] == version + 1 and first["env_steps"] > env_steps
    for actor, seen in actors_seen.items():
        run.wait_for(lambda: any(e["version"] > version for e in run.since("actor", actor, seen)), f"{actor} on the new start's weights")
    # All the new start refused: rollouts collected under the old one.
    assert set(run.rejected("learner")) <= {"wrong_incarnation"}


def test_run_completes_with_whole_rollouts_and_says_what_it_restarted(shared_run):
    run = shared_run
    assert run.finish() == 0  # deploy/control.sh finish, found the launcher from its address file
    assert not run.run_dir.launcher.exists()  # removed once the launcher ended
    results = run.run_dir.read_results()
    assert results["env_steps"] > 0 and results["env_steps"] % ROLLOUT_ENV_STEPS == 0
    summary = run.output().split("restarts during the run:")[-1].splitlines()[0]
    restarts = {name: int(times) for name, times in re.findall(r"([\w-]+) (\d+)", summary)}
    assert {"embedder", "learner", "actor-0", "actor-1"} <= set(restarts), summary


@pytest.fixture()
def supervisor_node():
    with open_session(BusConfig()) as session:
        node = Node(session, "supervision-test", "launcher", "0")
        yield node
        node.close()


def spawner(tmp_path: Path, code: str):
    """Spawn short Python processes that run `code` (a service that fails as the test wants)."""
    def spawn(name: str, instance: str) -> ServiceProcess:
        log = tmp_path / f"{instance}.log"
        with open(log, "ab") as stream:
            process = subprocess.Popen([sys.executable, "-c", code], stdout=stream, stderr=subprocess.STDOUT)
        return ServiceProcess(name, instance, process, log)
    return spawn


def supervise(node: Node, tmp_path: Path, code: str, config: SupervisionConfig) -> tuple[list[str], RunFailed | None]:
    """Supervise one service that runs `code` until it finishes for good or the run fails: what
    the supervisor said, and how the run failed (None: it did not)."""
    said: list[str] = []
    supervisor = Supervisor(config, node, spawner(tmp_path, code), said.append)
    supervisor.start([("actor", "actor-0")])
    deadline = time.monotonic() + WAIT_SECONDS
    try:
        while time.monotonic() < deadline:
            supervisor.check()
            if supervisor.services[0].process.poll() == 0 and supervisor.records["actor-0"].due is None:
                return said, None
            time.sleep(0.01)
    except RunFailed as failed:
        return said, failed
    pytest.fail(f"the supervisor neither gave up nor let the service finish: {said}")


def test_a_service_that_keeps_dying_is_restarted_with_growing_back_off_then_given_up(tmp_path, supervisor_node):
    config = SupervisionConfig(max_restarts=3, backoff_seconds=0.05, backoff_max_seconds=0.15)
    said, failed = supervise(supervisor_node, tmp_path, "import sys; sys.exit(3)", config)
    delays = [float(d) for d in re.findall(r"restarting it in ([\d.]+) s", " ".join(said))]
    assert delays == [0.05, 0.1, 0.15]
    assert isinstance(failed, RunFailed) and "actor-0 died (exit status 3) after 3 restarts" in str(failed)


def test_a_service_stopped_by_a_user_error_is_not_restarted(tmp_path, supervisor_node):
    code = "import sys; print('actgen actor: error: no config at /nowhere/config.json: is it a run directory?'); sys.exit(2)"
    said, failed = supervise(supervisor_node, tmp_path, code, SupervisionConfig())
    assert said == [] and "actor-0 stopped on an error: actgen actor: error: no config at /nowhere" in str(failed)


def test_a_service_that_finishes_is_left_alone(tmp_path, supervisor_node):
    said, failed = supervise(supervisor_node, tmp_path, "pass", SupervisionConfig())
    assert said == [] and failed is None


def test_the_launcher_exits_with_status_1_when_its_services_cannot_run(tmp_path):
    done = subprocess.run([sys.executable, "-m", "services.launch", "--preset", "smoke", "--actors", "1", "--run", str(tmp_path / "run"),
                           "--set", f"bus.config_file={tmp_path / 'missing.json5'}"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 1, done.stdout + done.stderr
    assert "run failed:" in done.stderr and "cannot load zenoh config" in done.stderr and "Traceback" not in done.stderr
