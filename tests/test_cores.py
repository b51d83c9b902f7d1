"""The launcher's core plan (services/launch/cores.py): the learner alone on cores of its own, the
other services on the rest, checked on real processes' affinity."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from services.launch.cores import available_cores, core_plan, pin


def test_the_learner_gets_its_threads_worth_of_cores_and_the_others_share_the_rest():
    plan = core_plan(frozenset({0, 1, 2, 3}), learner_threads=1)
    assert plan.cores_of("learner") == {0}
    for service in ("actor", "evaluator", "recorder", "viewer"):
        assert plan.cores_of(service) == {1, 2, 3}
    assert plan.cores_of("embedder") is None  # it trains before the others start: every core
    assert core_plan(frozenset({0, 1, 2, 3}), learner_threads=2).cores_of("actor") == {2, 3}


def test_no_plan_where_the_learner_would_leave_no_core_to_the_others():
    assert core_plan(frozenset({0, 1}), learner_threads=2) is None
    assert core_plan(frozenset({5}), learner_threads=1) is None


@pytest.mark.skipif(len(available_cores()) < 2, reason="needs two cores")
def test_a_pinned_process_runs_only_on_its_cores():
    cores = frozenset({min(available_cores())})
    child = subprocess.Popen([sys.executable, "-c", "import sys; sys.stdin.read()"], stdin=subprocess.PIPE)
    try:
        pin(child.pid, cores)
        assert os.sched_getaffinity(child.pid) == cores
    finally:
        child.communicate(b"")
    pin(child.pid, cores)  # it has exited: nothing to pin, and no error
