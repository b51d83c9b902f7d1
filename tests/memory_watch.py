"""The memory of a distributed run's processes, sampled from /proc while the test goes on.

`MemoryWatch` reads VmRSS (resident now) and VmHWM (the highest resident so far) of the launcher
and of each service it started, once a `period`, in a thread of its own, and files each sample
under the phase the test says it is in (`phase`), so that a test can compare a service's memory
before a fault, during it and after it.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from pathlib import Path

from bus_run import RunUnderTest, _children, _command_line

KIB = 1024


@dataclass(frozen=True)
class Sample:
    phase: str
    pid: int
    rss_bytes: int
    hwm_bytes: int


def memory_of(pid: int) -> tuple[int, int] | None:
    """(VmRSS, VmHWM) of a process in bytes; None once it has gone."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return None
    fields = dict(line.split(":", 1) for line in status.splitlines() if ":" in line)
    if "VmRSS" not in fields:  # a zombie
        return None
    return int(fields["VmRSS"].split()[0]) * KIB, int(fields["VmHWM"].split()[0]) * KIB


def service_processes(run: RunUnderTest) -> dict[str, int]:
    """The launcher (which holds the router) and each service it runs now, by label
    (`learner/0`, `actor/actor-1`), with their process ids."""
    processes = {"launcher/0": run.launcher.pid}
    for child in _children(run.launcher.pid):
        words = _command_line(child)
        service = next((word.removeprefix("services.") for word in words if word.startswith("services.")), None)
        if service is not None and "--instance" in words:
            processes[f"{service}/{words[words.index('--instance') + 1]}"] = child
    return processes


class MemoryWatch:
    """Samples the run's processes every `period` seconds until `stop`."""

    def __init__(self, run: RunUnderTest, period: float = 1.0):
        self.run = run
        self.period = period
        self.phase = "before"
        self.samples: dict[str, list[Sample]] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._watch, name="memory-watch", daemon=True)
        self._thread.start()

    def _watch(self) -> None:
        while not self._stop.wait(self.period):
            self.sample()

    def sample(self) -> None:
        phase = self.phase
        for label, pid in service_processes(self.run).items():
            memory = memory_of(pid)
            if memory is not None:
                self.samples.setdefault(label, []).append(Sample(phase, pid, *memory))

    def stop(self) -> None:
        self._stop.set()
        self._thread.join()

    def in_phase(self, label: str, phase: str) -> list[Sample]:
        return [sample for sample in self.samples.get(label, []) if sample.phase == phase]

    def last_rss(self, label: str, phase: str) -> int:
        return self.in_phase(label, phase)[-1].rss_bytes

    def peak_rss(self, label: str, phase: str) -> int:
        return max(sample.rss_bytes for sample in self.in_phase(label, phase))

    def pids(self, label: str) -> set[int]:
        return {sample.pid for sample in self.samples.get(label, [])}

    def table(self, phases: tuple[str, ...]) -> str:
        """RSS in MiB per process: the last sample before, then the peak in each later phase, and VmHWM at the end."""
        header = f"{'process':16s} {'RSS ' + phases[0]:>12s} " + " ".join(f"{'peak ' + phase:>14s}" for phase in phases[1:]) + f" {'VmHWM':>8s} samples"
        lines = [header]
        for label in sorted(self.samples):
            if not all(self.in_phase(label, phase) for phase in phases):
                lines.append(f"{label:16s} (not sampled in every phase)")
                continue
            peaks = " ".join(f"{self.peak_rss(label, phase) / 2**20:14.1f}" for phase in phases[1:])
            last = self.samples[label][-1]
            lines.append(f"{label:16s} {self.last_rss(label, phases[0]) / 2**20:12.1f} {peaks} {last.hwm_bytes / 2**20:8.1f} {len(self.samples[label])}")
        return "\n".join(lines)
