"""The memory of a distributed run's processes, sampled from /proc while the test goes on.

`MemoryWatch` reads VmRSS (resident now), VmHWM (the highest resident so far) and RssAnon (the
resident heap, stacks and anonymous mappings, which is where queued messages live) of the launcher
and of each service it started, once a `period`, in a thread of its own, and files each sample
under the phase the test says it is in (`phase`), so that a test can compare a service's memory
before a fault, during it and after it. With no swap, anonymous memory stays resident, while the
kernel may drop an idle process's file pages (shared libraries) and lower its VmRSS.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from pathlib import Path

from bus_run import RunUnderTest, child_processes, command_line

KIB = 1024


@dataclass(frozen=True)
class Sample:
    phase: str
    pid: int
    rss_bytes: int
    hwm_bytes: int
    anon_bytes: int


def memory_of(pid: int) -> tuple[int, int, int] | None:
    """(VmRSS, VmHWM, RssAnon) of a process in bytes; None once it has gone."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return None
    fields = dict(line.split(":", 1) for line in status.splitlines() if ":" in line)
    if "VmRSS" not in fields:  # a zombie
        return None
    return tuple(int(fields[name].split()[0]) * KIB for name in ("VmRSS", "VmHWM", "RssAnon"))


def service_processes(run: RunUnderTest) -> dict[str, int]:
    """The launcher (which holds the router) and each service it runs now, by label
    (`learner/0`, `actor/actor-1`), with their process ids."""
    processes = {"launcher/0": run.launcher.pid}
    for child in child_processes(run.launcher.pid):
        words = command_line(child)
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

    def last(self, label: str, phase: str, field: str = "rss_bytes") -> int:
        return getattr(self.in_phase(label, phase)[-1], field)

    def peak(self, label: str, phase: str, field: str = "rss_bytes") -> int:
        return max(getattr(sample, field) for sample in self.in_phase(label, phase))

    def growth(self, label: str, phase: str, field: str = "rss_bytes") -> int:
        """The highest value in `phase` less the last one before it ("before")."""
        return self.peak(label, phase, field) - self.last(label, "before", field)

    def pids(self, label: str) -> set[int]:
        return {sample.pid for sample in self.samples.get(label, [])}

    def table(self, phases: tuple[str, ...]) -> str:
        """VmRSS in MiB per process: the last sample of the first phase, then the peak in each later
        phase; VmHWM at the end; the growth of RssAnon in the second phase; how many samples."""
        header = (f"{'process':16s} {'RSS ' + phases[0]:>12s} " + " ".join(f"{'peak ' + phase:>14s}" for phase in phases[1:])
                  + f" {'VmHWM':>8s} {'anon +' + phases[1]:>14s} samples")
        lines = [header]
        for label in sorted(self.samples):
            if not all(self.in_phase(label, phase) for phase in phases):
                lines.append(f"{label:16s} (not sampled in every phase)")
                continue
            peaks = " ".join(f"{self.peak(label, phase) / 2**20:14.1f}" for phase in phases[1:])
            anon = (self.peak(label, phases[1], "anon_bytes") - self.last(label, phases[0], "anon_bytes")) / 2**20
            lines.append(f"{label:16s} {self.last(label, phases[0]) / 2**20:12.1f} {peaks} {self.samples[label][-1].hwm_bytes / 2**20:8.1f} "
                         f"{anon:14.1f} {len(self.samples[label])}")
        return "\n".join(lines)
