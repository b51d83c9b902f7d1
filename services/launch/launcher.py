"""Starts a run's services on loopback, follows its progress, stops everything when it is done.

Modes: distributed (each service its own process), sync (the same, with no policy lag), and
in-process (every service a thread on one zenoh session: the same classes, the same bus path).
The launcher holds the zenoh router the services connect to, so it is also the run's rendezvous.
The observers (recorder and viewer, unless turned off) start first and stop last: the others
start once the observers are subscribed, and the observers stop after the others have gone, so
the recording holds the whole run.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from typing import Protocol

import torch

from actgen.bus import schemas
from actgen.bus.codec import encode
from actgen.bus.node import Node
from actgen.bus.session import Session, open_session
from actgen.config import BusConfig, RunConfig
from actgen.errors import UserError
from actgen.message_sizes import transport_limit_mib
from actgen.runs import RunDir
from services.actor.service import ActorService
from services.common import Service, service_node
from services.embedder.service import EmbedderService
from services.evaluator.service import EvaluatorService
from services.launch.cores import available_cores, core_plan, pin
from services.launch.progress import RunProgress, Training
from services.launch.stopping import end_leftovers_of_killed_launcher, interrupts_kill, launcher_environment
from services.launch.supervise import RunFailed, ServiceProcess, Supervisor, describe_exit, log_tail
from services.learner.service import LearnerService
from services.recorder.service import RecorderService
from services.viewer.service import ViewerService

STOP_GRACE_SECONDS = 15.0
"""How long services get to exit after a stop before they are terminated."""
POLL_SECONDS = 0.2
STOPPED = "the run was stopped by a stop on its control key before its final evaluation; run the same command again to resume"
READY_SECONDS = 120.0
"""How long the recorder and the viewer get to start and subscribe (the run waits for them)."""

SERVICE_CLASSES = {"embedder": EmbedderService, "learner": LearnerService, "actor": ActorService, "evaluator": EvaluatorService,
                   "recorder": RecorderService, "viewer": ViewerService}


def say(message: str) -> None:
    print(f"actgen: {message}", flush=True)


def check_control(node: Node) -> None:
    """Read the control key (an unread inbox would fill up and hold back the router's session);
    a UserError when someone asked the run to stop."""
    if node.check_stop():
        raise UserError(STOPPED)


def free_loopback_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def router_bus(endpoint: str, run: RunConfig) -> BusConfig:
    """The launcher's router for `run`: listening on `endpoint` (loopback) alone, no multicast
    scouting, taking in no message larger than the run's transport limit."""
    return BusConfig(mode="router", listen=[endpoint], connect=[], multicast_scouting=False, lease_ms=run.bus.lease_ms,
                     max_message_mib=transport_limit_mib(run))


Plan = list[tuple[str, str]]
"""(service, instance) of services to start, in order."""


def service_plan(run: RunConfig) -> Plan:
    """(service, instance) of every service of the run, in start order."""
    actors = [("actor", f"actor-{i}") for i in range(run.actor.actors)]
    return [("embedder", "0"), ("learner", "0"), *actors, ("evaluator", "0")]


def observer_plan(record: bool, view: bool) -> Plan:
    """(service, instance) of the recorder and the viewer, where they are on."""
    return [(name, "0") for name, on in (("recorder", record), ("viewer", view)) if on]


class Launcher:
    def __init__(self, run: RunConfig, run_dir: str | os.PathLike, in_process: bool = False, quiet: bool = False, record: bool = True, view: bool = True):
        self.run = run
        self.run_dir = RunDir(run_dir)
        self.in_process = in_process
        self.quiet = quiet
        self.observers = observer_plan(record, view)
        self.run_id = self.run_dir.run_id
        self.endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
        self.progress = Training()

    def start(self) -> dict:
        """Run to the end; the contents of results.json."""
        started = time.time()
        earlier_results = self.run_dir.results_stamp()
        end_leftovers_of_killed_launcher(self.run_dir, STOP_GRACE_SECONDS, say)
        with open_session(router_bus(self.endpoint, self.run)) as session:
            say(f"bus router at {self.endpoint}, run id {self.run_id}")
            node = Node(session, self.run_id, "launcher", "0")
            self.run_dir.write_launcher_address(self.endpoint)
            try:
                self._console = RunProgress(node, self.run, self.progress, self.quiet)
                self._ready = {name: node.inbox(node.keys.metrics(name, "*"), schemas.METRICS, capacity=4, latest_only=True)
                               for name, _ in self.observers}
                if self.in_process:
                    runner: ServiceRunner = ThreadRunner(self.run, self.run_dir, session)
                else:
                    runner = ProcessRunner(self.run, self.run_dir, self.endpoint, node)
                self._run(runner, node, earlier_results)
            finally:
                self.run_dir.remove_launcher_address()
                node.close()
        return self.add_run_wall_time(started)

    def add_run_wall_time(self, started: float) -> dict:
        """Add to results.json "run_wall_s": the seconds from this launch (`started`, epoch seconds)
        to results.json being written, so every stage this launch ran (datasets, embedder,
        training, evaluation); the evaluator's own "wall_s" cannot see the stages before it. A run
        whose embeddings came from another run (`RunDir.adopt_embeddings`) says so in
        "embeddings_from", with the seconds their embedder took there."""
        results = self.run_dir.read_results()
        results["run_wall_s"] = round(self.run_dir.results.stat().st_mtime - started, 1)
        adopted = self.run_dir.adopted_embeddings()
        if adopted is not None:
            results["embeddings_from"] = adopted
        self.run_dir.write_results(results)
        return results

    def _run(self, runner: ServiceRunner, node: Node, earlier_results: tuple[int, int] | None) -> None:
        """Observers first, the services once the observers listen, until a new results.json is
        there (a finished run's results stay until new ones replace them)."""
        runner.start_observers(self.observers)
        try:
            self._wait_ready(runner.check)
            plan = service_plan(self.run)
            say("starting " + ", ".join(name if name != "actor" else instance for name, instance in plan))
            runner.start_services(plan)
            while self.run_dir.results_stamp() in (None, earlier_results):
                self._console.poll()
                node.publish_new_rejections(self._console.learner_version())
                runner.check()
                time.sleep(POLL_SECONDS)
                check_control(node)
            self._console.poll()  # the last split's result, published just before results.json
        finally:
            runner.stop()
        runner.finish()

    def _wait_ready(self, check: Callable[[], None]) -> None:
        """Wait for the first metrics of every observer, which each publishes once subscribed."""
        waiting = {name for name, _ in self.observers}
        if waiting:
            say(f"waiting for the {' and the '.join(sorted(waiting))} to subscribe")
        deadline = time.monotonic() + READY_SECONDS
        while True:
            waiting = {name for name in waiting if not self._ready[name].drain()}
            check()
            if not waiting:
                return
            if time.monotonic() > deadline:
                raise UserError(f"{', '.join(sorted(waiting))} did not start within {READY_SECONDS:.0f} s; see {self.run_dir.logs_dir}")
            time.sleep(POLL_SECONDS)


class ServiceRunner(Protocol):
    """How the launcher runs a run's services: as processes, or as threads of its own."""

    def start_observers(self, plan: Plan) -> None:
        """Start the recorder and the viewer: they are not restarted, and they stop last."""

    def start_services(self, plan: Plan) -> None:
        """Start the services that do the run's work."""

    def check(self) -> None:
        """Raise what stops the run (RunFailed, the error a service thread died of); restart what is due."""

    def stop(self) -> None:
        """Stop the services, then the observers."""

    def finish(self) -> None:
        """After a stop at the end of the run: say what the run's end should say, or raise the
        error a service failed with."""


class ProcessRunner:
    """Each service a process of its own (its log in `logs/`), supervised: restarted when it
    dies or hangs (services.launch.supervise)."""

    def __init__(self, run: RunConfig, run_dir: RunDir, endpoint: str, node: Node):
        self.run = run
        self.run_dir = run_dir
        self.endpoint = endpoint
        self.node = node
        run_dir.logs_dir.mkdir(exist_ok=True)
        self.cores = core_plan(available_cores(), run.learner.torch_threads) if run.supervision.pin_cores else None
        if self.cores is not None:
            say(f"cores: {self.cores.describe()}")
        self.observers: list[ServiceProcess] = []
        self.supervisor = Supervisor(run.supervision, node, self._spawn, say)

    def start_observers(self, plan: Plan) -> None:
        self.observers = [self._spawn(name, instance) for name, instance in plan]

    def start_services(self, plan: Plan) -> None:
        self.supervisor.start(plan)

    def check(self) -> None:
        """Observers are not restarted: one that dies fails the run, as a supervised service
        that is done for does."""
        for observer in self.observers:
            code = observer.process.poll()
            if code is not None and code != 0:
                raise RunFailed(f"{observer.label} stopped ({describe_exit(code)}); the end of {observer.log}:\n{log_tail(observer.log)}")
        self.supervisor.check()

    def stop(self) -> None:
        """A stop on the control key; the services get STOP_GRACE_SECONDS to exit, the observers
        (which leave once the services have gone) their linger time more. An interrupt meanwhile
        kills them all at once."""
        self.node.publisher(self.node.keys.control, reliable=True).put(encode(schemas.CONTROL, {"command": "stop", "reason": "run finished"}))
        with interrupts_kill(lambda: [*self.supervisor.services, *self.observers], say):
            self._end(self.supervisor.services, STOP_GRACE_SECONDS)
            self._end(self.observers, self.run.record.linger_seconds + STOP_GRACE_SECONDS)

    def finish(self) -> None:
        if self.supervisor.restart_counts():
            say("restarts during the run: " + ", ".join(f"{label} {count}" for label, count in self.supervisor.restart_counts().items()))

    def _spawn(self, name: str, instance: str) -> ServiceProcess:
        log = self.run_dir.log(name if name != "actor" else instance)
        command = [sys.executable, "-m", f"services.{name}", "--run", str(self.run_dir), "--instance", instance, "--connect", self.endpoint]
        with open(log, "ab") as stream:
            process = subprocess.Popen(command, stdout=stream, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=launcher_environment())
        if self.cores is not None:
            pin(process.pid, self.cores.cores_of(name))
        return ServiceProcess(name, instance, process, log)

    @staticmethod
    def _end(services: list[ServiceProcess], grace: float) -> None:
        """Wait up to `grace` seconds for `services` to exit, then terminate, then kill, what is left."""
        running = [service for service in services if service.process.poll() is None]
        if not running:
            return
        say(f"stopping: waiting up to {grace:.0f} s for {', '.join(service.label for service in running)} to exit (interrupt again to kill them now)")
        deadline = time.monotonic() + grace
        for service in running:
            try:
                service.process.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                say(f"{service.label} did not exit within {grace:.0f} s; terminating it")
                service.process.terminate()
        for service in running:
            try:
                service.process.wait(timeout=5)
            except subprocess.TimeoutExpired:
                say(f"{service.label} did not exit on SIGTERM; killing it")
                service.process.kill()
                service.process.wait()


class ThreadRunner:
    """Every service a thread of the launcher, each with a node on the launcher's session: the
    same classes and the same bus path as processes, and torch computing with the learner's threads."""

    def __init__(self, run: RunConfig, run_dir: RunDir, session: Session):
        self.run = run
        self.run_dir = run_dir
        self.session = session
        self.run_id = run_dir.run_id
        self.errors: list[BaseException] = []
        self.observers: list[tuple[Node, threading.Thread]] = []
        self.services: list[tuple[Node, threading.Thread]] = []
        torch.set_num_threads(run.learner.torch_threads)

    def start_observers(self, plan: Plan) -> None:
        self.observers = self._start(plan)

    def start_services(self, plan: Plan) -> None:
        self.services = self._start(plan)

    def check(self) -> None:
        if self.errors:
            raise self.errors[0]

    def stop(self) -> None:
        self._end(self.services)
        self._end(self.observers)

    def finish(self) -> None:
        self.check()

    def _start(self, plan: Plan) -> list[tuple[Node, threading.Thread]]:
        started = []
        for name, instance in plan:
            node = service_node(self.session, self.run_dir, name, instance)
            service = SERVICE_CLASSES[name](node, self.run, self.run_dir, instance)
            thread = threading.Thread(target=self._guarded, args=(service,), name=f"{name}-{instance}", daemon=True)
            thread.start()
            started.append((node, thread))
        return started

    def _guarded(self, service: Service) -> None:
        try:
            service.run()
        except BaseException as error:  # reported by the launcher's thread
            self.errors.append(error)

    @staticmethod
    def _end(started: list[tuple[Node, threading.Thread]]) -> None:
        for node, _ in started:
            node.request_stop()
        for _, thread in started:
            thread.join(STOP_GRACE_SECONDS)
        for node, _ in started:
            node.close()


def results_table(results: dict) -> str:
    """The final scores as the console shows them: each split's score, its 95% interval (Wilson's
    for a success rate, not centred on the score) and its episodes; the whole run's wall time (and
    where its embeddings came from, when another run built them)."""
    wall = results["run_wall_s"]
    lines = [
        f"{results['env']} / {results['config']} / seed {results['seed']} / {results['method']}: {results['metric']} "
        f"(best version {results['best_version']}, {results['env_steps']:,} env steps, {wall:.0f} s)",
        f"  {'split':6s} {'score':>7s}  {'95% interval (' + results['interval'] + ')':>24s} {'episodes':>9s}",
    ]
    for split in ("train", "val", "test"):
        low, high = results["ci95_low"][split], results["ci95_high"][split]
        lines.append(f"  {split:6s} {results['score'][split]:7.3f}  {f'[{low:.3f}, {high:.3f}]':>24s} {results['episodes'][split]:9d}")
    adopted = results.get("embeddings_from")
    if adopted:
        lines.append(f"  embeddings from {adopted['run']}: their embedder's {adopted['wall_seconds']:.0f} s are not in the {wall:.0f} s")
    return "\n".join(lines)

