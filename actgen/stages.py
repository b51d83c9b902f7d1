"""How long library work (building datasets, training an embedder, evaluating) tells whoever runs
it how far it got, and learns that they want it to stop, without knowing who they are.

The caller wraps the work in `watching(should_stop, report)`; the work's loops call `advance`
after each unit of work (a dataset chunk, an epoch, an episode) and `check_stop` in between.
Both raise `StopRequested` once `should_stop()` is true, so the work ends between two units and
whatever it wrote before (atomically) stays. Outside `watching`, both cost one look-up and do
nothing: the library's own commands run as before. The hook is a context variable, so each
thread (a service of an in-process run) has its own.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from dataclasses import dataclass

Report = Callable[[str, int, int], None]
"""Called with (stage, units done, units in all), such as ("epochs", 3, 50)."""


class StopRequested(Exception):
    """The caller of some long work asked it to stop; raised inside the work's loop."""


@dataclass(frozen=True)
class Watcher:
    should_stop: Callable[[], bool]
    report: Report


_watcher: ContextVar[Watcher | None] = ContextVar("actgen_stage_watcher", default=None)


@contextmanager
def watching(should_stop: Callable[[], bool], report: Report | None = None) -> Iterator[None]:
    """Within this block, long work reports its progress to `report` and stops (raising
    `StopRequested`) once `should_stop()` returns true."""
    token = _watcher.set(Watcher(should_stop, report or (lambda stage, done, total: None)))
    try:
        yield
    finally:
        _watcher.reset(token)


def check_stop(stage: str) -> None:
    """Raise `StopRequested` if the watcher asks the work to stop."""
    watcher = _watcher.get()
    if watcher is not None and watcher.should_stop():
        raise StopRequested(f"stopped during {stage}")


def advance(stage: str, done: int, total: int) -> None:
    """Say that `done` of `total` units of `stage` are done, then `check_stop`."""
    watcher = _watcher.get()
    if watcher is not None:
        watcher.report(stage, done, total)
    check_stop(stage)
