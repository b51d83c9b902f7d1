"""That no service outlives its launcher, however the launcher is stopped.

One interrupt (Ctrl-C, SIGTERM) stops the run: the services are asked to stop and waited for. An
interrupt during that wait kills them at once (`interrupts_kill`). A launcher killed outright
(SIGKILL) cannot do either: each service it started has the kernel send it SIGTERM when the
launcher dies (services.common.end_with_launcher, through `launcher_environment`), and the next
launcher of the same run directory ends whatever is left of the killed one's
(`end_leftovers_of_killed_launcher`) before it starts its own.
"""

from __future__ import annotations

import json
import os
import signal
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

from actgen.runs import RunDir
from services.common import LAUNCHER_PID_VARIABLE
from services.launch.supervise import ServiceProcess

INTERRUPTS = (signal.SIGINT, signal.SIGTERM)
LEFTOVER_POLL_SECONDS = 0.1


def launcher_environment() -> dict[str, str]:
    """The environment of a service process this launcher starts."""
    return os.environ | {"PYTHONUNBUFFERED": "1", LAUNCHER_PID_VARIABLE: str(os.getpid())}


@contextmanager
def interrupts_kill(processes: Callable[[], list[ServiceProcess]], say: Callable[[str], None]) -> Iterator[None]:
    """Within this block (the wait for services to stop), SIGINT and SIGTERM kill every process of
    `processes()` still running, instead of interrupting the wait; what was killed is said as the
    block ends (printing from a handler could break into a print of the main thread's). Only the
    main thread can handle signals; elsewhere the block changes nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    killed: list[str] = []

    def kill_now(signum: int, frame) -> None:
        running = [service for service in processes() if service.process.returncode is None]
        for service in running:
            service.process.kill()
        killed.append(f"{signal.Signals(signum).name} during the stop: killed {', '.join(service.label for service in running) or 'nothing'}")

    previous = {signum: signal.signal(signum, kill_now) for signum in INTERRUPTS}
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        for line in killed:
            say(line)


def end_leftovers_of_killed_launcher(run_dir: RunDir, grace_seconds: float, say: Callable[[str], None]) -> None:
    """If the last launcher of `run_dir` was killed (its address file is there, its process gone),
    wait up to `grace_seconds` for the processes it started to exit, then kill those left."""
    killed = _killed_launcher(run_dir.launcher)
    if killed is None:
        return
    leftovers = processes_started_by(killed)
    if not leftovers:
        return
    say(f"the last launcher of {run_dir.path} (process {killed}) was killed; waiting up to {grace_seconds:.0f} s "
        f"for the {len(leftovers)} process{'es' if len(leftovers) != 1 else ''} it started to exit")
    deadline = time.monotonic() + grace_seconds
    while leftovers and time.monotonic() < deadline:
        time.sleep(LEFTOVER_POLL_SECONDS)
        leftovers = processes_started_by(killed)
    for pid in leftovers:
        say(f"process {pid} of the killed launcher did not exit; killing it")
        _kill(pid)


def processes_started_by(launcher_pid: int) -> list[int]:
    """Running processes (of this user) that launcher `launcher_pid` started as services, and the
    pool workers those started (a service's own helpers, such as a rerun viewer, are left alone)."""
    marker = f"{LAUNCHER_PID_VARIABLE}={launcher_pid}".encode()
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            if marker in (entry / "environ").read_bytes().split(b"\0") and _is_service(entry) and not _is_zombie(entry):
                found.append(int(entry.name))
        except OSError:  # gone, or not ours
            continue
    return found


def _is_service(entry: Path) -> bool:
    words = (entry / "cmdline").read_bytes().split(b"\0")
    started_as_service = any(words[i] == b"-m" and words[i + 1].startswith(b"services.") for i in range(len(words) - 1))
    return started_as_service or any(b"multiprocessing" in word for word in words)


def _killed_launcher(address: Path) -> int | None:
    try:
        pid = int(json.loads(address.read_text())["pid"])
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return None if Path(f"/proc/{pid}").exists() else pid


def _is_zombie(entry: Path) -> bool:
    return (entry / "stat").read_text().rsplit(")", 1)[-1].split()[0] == "Z"


def _kill(pid: int) -> None:
    try:
        os.kill(pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
