"""Keeps a run's service processes alive: a service that dies, or hangs for a whole bus lease, is
restarted after a back-off that doubles with each restart, until it has been restarted
`max_restarts` times within the window; then the run fails. A service that stops on a user
error (exit status 2) is not restarted: the same input would stop it again.
"""

from __future__ import annotations

import signal
import subprocess
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from actgen.bus.node import Liveliness, Node
from actgen.config import SupervisionConfig
from actgen.errors import USER_ERROR_STATUS


TAIL_LINES = 8
"""Lines of a dead service's log that the launcher's message about it shows."""


class RunFailed(Exception):
    """The run cannot go on: a service failed for good."""


@dataclass
class ServiceProcess:
    name: str
    instance: str
    process: subprocess.Popen
    log: Path
    seen_alive: bool = False
    """Whether this process's liveliness token has appeared (so its going means it hung)."""
    missing_since: float | None = None
    """Since when its token has been away while the process runs (monotonic seconds)."""

    @property
    def label(self) -> str:
        return self.name if self.name != "actor" else self.instance


@dataclass
class RestartRecord:
    times: list[float] = field(default_factory=list)
    """When each restart was decided (monotonic seconds)."""
    due: float | None = None
    """When the pending restart is due, if one is."""
    total: int = 0


Spawn = Callable[[str, str], ServiceProcess]


def describe_exit(code: int) -> str:
    if code < 0:
        return f"killed by {signal.Signals(-code).name}"
    return f"exit status {code}"


class Supervisor:
    def __init__(self, config: SupervisionConfig, node: Node, spawn: Spawn, say: Callable[[str], None]):
        self.config = config
        self.node = node
        self.spawn = spawn
        self.say = say
        self.services: list[ServiceProcess] = []
        self.records: dict[str, RestartRecord] = {}
        self.watches: dict[str, Liveliness] = {}

    def start(self, plan: list[tuple[str, str]]) -> None:
        for name, instance in plan:
            if name not in self.watches:
                self.watches[name] = self.node.watch(name)
            service = self.spawn(name, instance)
            self.services.append(service)
            self.records[service.label] = RestartRecord()

    def check(self) -> None:
        """Notice deaths and hangs, restart what is due; RunFailed when a service is done for."""
        alive = {name: watch.poll() for name, watch in self.watches.items()}
        now = time.monotonic()
        for index, service in enumerate(self.services):
            record = self.records[service.label]
            if record.due is not None:
                if now >= record.due:
                    record.due = None
                    self.services[index] = self.spawn(service.name, service.instance)
                    self.say(f"{service.label} restarted")
                continue
            code = service.process.poll()
            if code is None:
                self._check_hung(service, service.instance in alive[service.name], now)
            elif code != 0:
                self._schedule_restart(service, code, record, now)

    def _check_hung(self, service: ServiceProcess, token_alive: bool, now: float) -> None:
        if token_alive:
            service.seen_alive, service.missing_since = True, None
            return
        if not service.seen_alive or not self.config.restart_hung:
            return
        if service.missing_since is None:
            service.missing_since = now
        elif now - service.missing_since >= self.config.absence_grace_seconds:
            self.say(f"{service.label} stopped answering (its liveliness token expired {now - service.missing_since:.0f} s ago, "
                     "the process still runs); killing it")
            service.process.kill()
            service.process.wait()

    def _schedule_restart(self, service: ServiceProcess, code: int, record: RestartRecord, now: float) -> None:
        if code == USER_ERROR_STATUS:
            raise RunFailed(f"{service.label} stopped on an error: {last_line(service.log)}")
        record.times = [t for t in record.times if now - t < self.config.restart_window_seconds]
        if len(record.times) >= self.config.max_restarts:
            raise RunFailed(f"{service.label} died ({describe_exit(code)}) after {len(record.times)} restarts within "
                            f"{self.config.restart_window_seconds:.0f} s; the end of {service.log}:\n{log_tail(service.log)}")
        delay = min(self.config.backoff_max_seconds, self.config.backoff_seconds * 2 ** len(record.times))
        record.times.append(now)
        record.total += 1
        record.due = now + delay
        self.say(f"{service.label} died ({describe_exit(code)}); restarting it in {delay:g} s "
                 f"(restart {len(record.times)} of at most {self.config.max_restarts} within {self.config.restart_window_seconds:.0f} s); "
                 f"the end of {service.log}:\n{log_tail(service.log)}")

    def restart_counts(self) -> dict[str, int]:
        """Restarts of every service that was restarted at least once, over the whole run."""
        return {label: record.total for label, record in self.records.items() if record.total}


def last_lines(log: Path, count: int) -> list[str]:
    """The last `count` lines a service wrote to its log (its error message last, when it stopped on one)."""
    try:
        lines = log.read_text(errors="replace").strip().splitlines()
    except OSError:
        return [f"(no log at {log})"]
    return lines[-count:] if lines else [f"(empty log {log})"]


def last_line(log: Path) -> str:
    """The last line a service wrote to its log."""
    return last_lines(log, 1)[0]


def log_tail(log: Path) -> str:
    """The last TAIL_LINES lines of a service's log, indented, to show under a message about it."""
    return "\n".join(f"    | {line}" for line in last_lines(log, TAIL_LINES))
