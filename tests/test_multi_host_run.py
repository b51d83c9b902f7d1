"""A whole run across hosts (issue 20, item 4; slow): router, embedder, learner, evaluator and two
actors, each on a host of its own (a network namespace), with mutual TLS and access control, train
the grid world's smoke preset to results.json while the network fails under them:

1. actor-0's link goes down for 20 s and comes back: the learner trains on actor-1's rollouts
   alone, and actor-0 rejoins and is trained on again;
2. the router is killed, and started again 10 s later: every service's session reconnects, every
   liveliness token comes back and training goes on with both actors;
3. the learner's process is stopped (SIGSTOP) for 15 s, longer than the lease: the router drops its
   session with whatever was queued for it, and when it continues training goes on (actors that
   see the learner come back at the version of their last rollout send that rollout again);
4. a client with a valid actor certificate publishes and serves forged weights (the current learner
   start's, far ahead and final) and forged embeddings: the router refuses them, so no service
   receives them, counts them or follows them.

Training is ended with `deploy/control.sh finish --bus-config` once the faults are over (the run's
steps are set too high to end by themselves on a loaded machine first), then the final evaluation
writes results.json. Everything the hosts logged, and a timeline, are in the test's directory.

    scripts/test.sh -m slow tests/test_multi_host_run.py -s

Waits have generous limits; nothing asserts how long anything took.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from multi_host_client import FORGED_MODEL_ID, FORGED_VERSION_AHEAD
from hosts import Hosts, make_certs, namespaces, netns_unavailable

from actgen.record.metrics_table import read_metrics
from actgen.runs import RunDir

ROOT = Path(__file__).resolve().parents[1]
CLIENT = Path(__file__).with_name("multi_host_client.py")
ROLES = ("router", "embedder", "learner", "evaluator", "actor-0", "actor-1", "operator", "rogue")
SERVICES = ("embedder", "learner", "evaluator", "actor-0", "actor-1")
ROUTER_PORT = 7447
OVERRIDES = (
    "ppo.total_env_steps=100000000",  # ended by a finish once the faults are over
    "ppo.lr_env_steps=100000000",
    "actor.rollouts_ahead=1",  # as the local presets: one actor alone fills a batch while the other is away
    "learner.checkpoint_every=5",
    "evaluator.every_versions=1000000",  # the final evaluation only: the machine's cores go to training
)
LINK_DOWN_SECONDS = 20.0
ROUTER_DOWN_SECONDS = 10.0
LEARNER_STOP_SECONDS = 15.0
"""Longer than the lease (zenoh's 10 s): the router drops the stopped learner's session and what was queued for it."""
WAIT_SECONDS = 300.0
START_SECONDS = 1200.0
"""The embedder trains before anything else can start: on a loaded 2-core machine, minutes."""
POLL_SECONDS = 0.5


class MultiHostRun:
    """The run's processes, one per host, and what they wrote (metrics tables, logs, the observer's log)."""

    def __init__(self, base: Path, hosts: Hosts, certs: Path):
        self.base, self.hosts, self.certs = base, hosts, certs
        self.run_dir = RunDir(base / "multi-host")
        self.logs = base / "logs"
        self.logs.mkdir()
        self.processes: dict[str, subprocess.Popen] = {}
        self.timeline: list[dict] = []
        self.started = time.time()

    def start(self, role: str, *command: str) -> None:
        with open(self.logs / f"{role}.log", "ab") as log:
            self.processes[role] = subprocess.Popen([*self.hosts.prefix(role), sys.executable, *command], cwd=ROOT, stdout=log,
                                                    stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                                    env=os.environ | {"PYTHONUNBUFFERED": "1"})

    def start_service(self, role: str) -> None:
        service, instance = ("actor", role) if role.startswith("actor-") else (role, "0")
        self.start(role, "-m", f"services.{service}", "--run", str(self.run_dir.path), "--instance", instance,
                   "--bus-config", str(self.certs / f"{role}.json5"))

    def start_router(self) -> None:
        self.start("router", "-m", "services.router", "--bus-config", str(self.certs / "router.json5"), "--run", str(self.run_dir.path))
        self.wait_for(lambda: "serving" in self.log("router").split("router down")[-1], "the router serving")

    def kill_router(self) -> None:
        router = self.processes.pop("router")
        router.kill()
        router.wait(timeout=30)
        with open(self.logs / "router.log", "a") as log:
            log.write("--- router down (SIGKILL by the test) ---\n")

    def client(self, mode: str, role: str, profile: str) -> Path:
        log = self.base / f"{mode}.jsonl"
        self.start(role, str(CLIENT), mode, str(self.certs / profile), self.run_dir.run_id, str(log))
        return log

    def event(self, what: str, **fields: object) -> None:
        self.timeline.append({"at_s": round(time.time() - self.started, 1), "event": what,
                              "learner_version": self.learner_version(), **fields})
        print(self.timeline[-1], flush=True)

    def log(self, role: str) -> str:
        path = self.logs / f"{role}.log"
        return path.read_text(errors="replace") if path.exists() else ""

    def table(self, name: str):
        """One service's metrics table so far (None before it wrote any)."""
        path = self.run_dir.metrics_table(name)
        return read_metrics(path) if path.exists() else None

    def metrics(self, table: str, name: str) -> list[float]:
        """Every value of one metric in one service's table so far."""
        found = self.table(table)
        return [float(value) for series in found.series(name) for value in series.values] if found else []

    def learner_version(self) -> int:
        """The learner's latest weights version by its table (the step of its metrics), -1 before any."""
        found = self.table("learner")
        steps = [int(series.steps[-1]) for series in found.series("env_steps")] if found else []
        return steps[-1] if steps else -1

    def learner(self, name: str) -> float:
        """The learner's latest value of a metric, 0 before any."""
        values = self.metrics("learner", name)
        return values[-1] if values else 0.0

    def rejections(self, table: str) -> dict[str, float]:
        """The latest count of every rejection reason a service published."""
        found = self.table(table)
        return {name: float(found.series(name)[0].values[-1]) for name in found.names() if name.startswith("rejected/")} if found else {}

    def stop(self, role: str) -> int:
        process = self.processes[role]
        process.send_signal(signal.SIGTERM)
        return process.wait(timeout=60)

    def wait_for(self, condition: Callable[[], object], what: str, timeout: float = WAIT_SECONDS) -> object:
        deadline = time.monotonic() + timeout
        while not (value := condition()):
            dead = {role: process.returncode for role, process in self.processes.items() if process.poll() not in (None, 0)}
            if dead:
                pytest.fail(f"{dead} exited while waiting for {what}:\n" + "\n".join(self.log(role)[-2000:] for role in dead))
            if time.monotonic() > deadline:
                pytest.fail(f"no {what} after {timeout:.0f} s; timeline {self.timeline}")
            time.sleep(POLL_SECONDS)
        return value

    def run_for(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        self.wait_for(lambda: time.monotonic() >= deadline, f"{seconds:.0f} s to pass", timeout=seconds + WAIT_SECONDS)

    def used(self, actor: str) -> float:
        return self.learner(f"used/{actor}")

    def stop_all(self) -> dict[str, int | None]:
        """SIGTERM to every process still running; their exit statuses."""
        for process in self.processes.values():
            if process.poll() is None:
                process.send_signal(signal.SIGTERM)
        statuses = {}
        for role, process in self.processes.items():
            try:
                statuses[role] = process.wait(timeout=60)
            except subprocess.TimeoutExpired:
                process.kill()
                statuses[role] = process.wait()
        return statuses


def observed(log: Path) -> list[dict]:
    return [json.loads(line) for line in log.read_text().splitlines()] if log.exists() else []


def token_events(entries: list[dict], key: str) -> list[tuple[float, str]]:
    return [(entry["time"], entry["event"]) for entry in entries if entry["kind"] == "token" and entry["key"] == key]


def prepare(run_dir: Path) -> None:
    """The run directory every host shares: config.json and the action datasets."""
    command = [sys.executable, "-m", "actgen.cli", "datasets", "--env", "gridworld", "--preset", "smoke", "--run", str(run_dir)]
    done = subprocess.run(command + [part for override in OVERRIDES for part in ("--set", override)], cwd=ROOT,
                          capture_output=True, text=True, timeout=WAIT_SECONDS)
    assert done.returncode == 0, done.stdout + done.stderr


@pytest.mark.slow
@pytest.mark.timeout(3600)
def test_a_whole_run_across_hosts_survives_link_loss_router_loss_and_a_rogue_actor(tmp_path):
    reason = netns_unavailable()
    if reason:
        pytest.skip(reason)
    with namespaces(ROLES) as hosts:
        certs = make_certs(tmp_path / "certs", f"{hosts.address['router']}:{ROUTER_PORT}", actors=3)
        run = MultiHostRun(tmp_path, hosts, certs)
        prepare(run.run_dir.path)
        try:
            report = faults(run)
        finally:
            report_statuses = run.stop_all()
            (tmp_path / "timeline.json").write_text(json.dumps(run.timeline, indent=2))
    print(json.dumps(report, indent=2), flush=True)
    assert all(status == 0 for status in report_statuses.values()), report_statuses


def faults(run: MultiHostRun) -> dict:
    """The run, its faults and what the test checks of each; a report of the figures."""
    run.start_router()
    observer = run.client("observe", "operator", "launcher.json5")
    for role in SERVICES:
        run.start_service(role)
    run.wait_for(lambda: run.used("actor-0") >= 2 and run.used("actor-1") >= 2, "training on both actors' rollouts", START_SECONDS)
    run.event("training on both actors")

    down_used = {actor: run.used(actor) for actor in ("actor-0", "actor-1")}
    down_version = run.learner_version()
    run.hosts.set_link("actor-0", up=False)
    run.event("actor-0 link down")
    run.run_for(LINK_DOWN_SECONDS)
    up_used = {actor: run.used(actor) for actor in ("actor-0", "actor-1")}
    run.hosts.set_link("actor-0", up=True)
    run.event("actor-0 link up", used_while_down={actor: up_used[actor] - down_used[actor] for actor in up_used})
    assert run.learner_version() > down_version, "the learner stopped while actor-0 was away"
    assert up_used["actor-1"] > down_used["actor-1"], "the learner did not train on actor-1 alone"
    run.wait_for(lambda: run.used("actor-0") > up_used["actor-0"], "actor-0's rollouts used again after its link came back")
    run.event("actor-0 used again")

    before_router = {actor: run.used(actor) for actor in ("actor-0", "actor-1")} | {"version": run.learner_version()}
    run.kill_router()
    run.event("router killed")
    run.run_for(ROUTER_DOWN_SECONDS)
    router_up_at = time.time()
    run.start_router()
    run.event("router started again")
    run.wait_for(lambda: run.learner_version() >= before_router["version"] + 3
                 and all(run.used(actor) > before_router[actor] for actor in ("actor-0", "actor-1")),
                 "training on both actors after the router came back")
    run.event("training on both actors again")

    before_stop = {actor: run.used(actor) for actor in ("actor-0", "actor-1")} | {"version": run.learner_version()}
    run.processes["learner"].send_signal(signal.SIGSTOP)
    run.event("learner stopped (SIGSTOP)")
    run.run_for(LEARNER_STOP_SECONDS)
    run.processes["learner"].send_signal(signal.SIGCONT)
    run.event("learner continued (SIGCONT)")
    run.wait_for(lambda: run.learner_version() >= before_stop["version"] + 3
                 and all(run.used(actor) > before_stop[actor] for actor in ("actor-0", "actor-1")),
                 "training on both actors after the learner continued")
    run.event("training on both actors again")

    rogue = run.client("rogue", "rogue", "actor-2.json5")
    run.wait_for(lambda: any(entry["kind"] == "published" for entry in observed(rogue)), "the rogue's forgeries published")
    after_rogue = run.learner_version()
    run.event("rogue published forged weights and embeddings")
    run.wait_for(lambda: run.learner_version() >= after_rogue + 3, "three more updates after the forgeries")

    finish_at = time.time()
    finish = subprocess.run([*run.hosts.prefix("operator"), sys.executable, "-m", "services.control", "finish", "--run", str(run.run_dir.path),
                             "--bus-config", str(run.certs / "launcher.json5")], cwd=ROOT, capture_output=True, text=True, timeout=WAIT_SECONDS)
    assert finish.returncode == 0, finish.stdout + finish.stderr
    run.event("finish sent")
    run.wait_for(lambda: run.run_dir.results.exists(), "results.json")
    run.event("results.json written")
    for role in ("evaluator", "actor-0", "actor-1"):
        run.wait_for(lambda role=role: run.processes[role].poll() is not None, f"the {role} to exit by itself")

    assert run.stop("rogue") == 0
    entries = observed(observer)
    check_rejoins(entries, router_up_at)
    return check_accounting(run) | check_rogue(run, entries, observed(rogue), finish_at) | {
        "results": {key: run.run_dir.read_results()[key] for key in ("score", "ci95", "env_steps")}, "timeline": run.timeline}


def check_rejoins(entries: list[dict], router_up_at: float) -> None:
    """The observer saw actor-0's token go and come back, and every service's after the router's restart."""
    assert [event for _, event in token_events(entries, "alive/actor/actor-0")][:3] == ["put", "delete", "put"]
    for key in ("alive/embedder/0", "alive/learner/0", "alive/evaluator/0", "alive/actor/actor-0", "alive/actor/actor-1"):
        assert any(at > router_up_at and event == "put" for at, event in token_events(entries, key)), f"{key} did not come back"


def check_accounting(run: MultiHostRun) -> dict:
    """No rollout trained on was stale, none twice, and every rollout the learner took in was used,
    dropped (stale, or a copy an actor sent again) or is still waiting; per actor, what it sent and
    what reached the learner; and how many never came (`lost`, from the gaps in their numbers)."""
    assert max(run.metrics("learner", "lag_max")) <= run.run_dir.read_config().learner.max_policy_lag
    accounting: dict[str, dict[str, int]] = {}
    for actor in ("actor-0", "actor-1"):
        collected = int(max(series.steps.max() for series in run.table(actor).series("version")))
        resent = int(max(run.metrics(actor, "rollouts_resent")))
        received, used = int(run.learner(f"received/{actor}")), int(run.used(actor))
        assert used <= received <= collected + 1 + resent, (actor, used, received, collected, resent)
        accounting[actor] = {"collected": collected, "resent": resent, "received": received, "used": used}
    dropped = {reason: int(run.learner(f"dropped/{reason}")) for reason in ("stale", "duplicate", "lost")}
    waiting = sum(entry["received"] - entry["used"] for entry in accounting.values()) - dropped["stale"] - dropped["duplicate"]
    assert waiting >= 0
    return {"rollouts": accounting | {"dropped": dropped, "waiting_at_the_end": waiting}}


def check_rogue(run: MultiHostRun, entries: list[dict], rogue: list[dict], finish_at: float) -> dict:
    """The rogue was admitted (it saw the learner's weights) but nothing it forged reached anyone."""
    admitted = next(entry for entry in rogue if entry["kind"] == "admitted")
    forged_version = admitted["version"] + FORGED_VERSION_AHEAD
    weights = [entry for entry in entries if entry["kind"] in ("actgen.weights", "reply/actgen.weights")]
    embeddings = [entry for entry in entries if entry["kind"] in ("actgen.embeddings", "reply/actgen.embeddings")]
    assert weights and embeddings, "the observer saw no weights or embeddings at all"
    assert all(entry.get("version", 0) < forged_version and not entry.get("rejected") for entry in weights)
    assert all(entry.get("model_id") != FORGED_MODEL_ID for entry in embeddings)
    assert all(not entry["final"] for entry in weights if entry["time"] < finish_at)
    for actor in ("actor-0", "actor-1"):
        assert max(run.metrics(actor, "version")) < forged_version
    assert [entry["count"] for entry in rogue if entry["kind"] == "queries_answered"] == [0], "a query reached the rogue's queryables"
    rejections = {table: run.rejections(table) for table in ("embedder", "learner", "evaluator", "actor-0", "actor-1")}
    assert not any(rejections.values()), f"a hostile message reached a service: {rejections}"
    return {"rogue": {"forged_version": forged_version, "weights_seen_by_observer": len(weights), "embeddings_seen_by_observer": len(embeddings)}}
