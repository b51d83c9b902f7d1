"""Which cores each service process may run on, with `supervision.pin_cores`.

Where the learner's update is the step a run waits for (the grid world's `local` preset), and
there are more cores than its threads, it gets cores of its own and every other service shares
the rest: three busy processes on two cores would otherwise each get two thirds of one, the update
included. Where the actors' envs are the bound (stacking, CREATE) this would halve what they get,
so it is off by default. The embedder is left on every core, as it works before the others start.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

UNPINNED = frozenset({"embedder"})
"""Services that run before training starts, on every core."""


@dataclass(frozen=True)
class CorePlan:
    learner: frozenset[int]
    shared: frozenset[int]

    def cores_of(self, service: str) -> frozenset[int] | None:
        """The cores `service` may run on (None: every core)."""
        if service in UNPINNED:
            return None
        return self.learner if service == "learner" else self.shared

    def describe(self) -> str:
        return f"learner on core {format_cores(self.learner)}, the other services on {format_cores(self.shared)}"


def format_cores(cores: frozenset[int]) -> str:
    return ", ".join(str(core) for core in sorted(cores))


def core_plan(available: frozenset[int], learner_threads: int) -> CorePlan | None:
    """The learner's cores (the first `learner_threads` of `available`) and everyone else's, or
    None where that would leave the others no core."""
    if len(available) <= learner_threads:
        return None
    ordered = sorted(available)
    return CorePlan(frozenset(ordered[:learner_threads]), frozenset(ordered[learner_threads:]))


def available_cores() -> frozenset[int]:
    """The cores this process may run on (what a container or `taskset` allows, not the machine's count)."""
    return frozenset(os.sched_getaffinity(0))


def pin(pid: int, cores: frozenset[int] | None) -> None:
    """Keep process `pid` on `cores` (None: leave it where it may run). A process that has already
    exited is left to the supervisor, which sees it go."""
    if cores is None:
        return
    try:
        os.sched_setaffinity(pid, cores)
    except ProcessLookupError:
        pass
