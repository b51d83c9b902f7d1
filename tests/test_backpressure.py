"""Back-pressure (issue 20, item 5): the learner of a distributed smoke run is stopped (SIGSTOP)
for a minute, right after an update, and continued (SIGCONT). Meanwhile the memory of every
process of the run (VmRSS, and RssAnon: the heap, where queued messages would be) is sampled
once a second.

What must hold: the actors and the recorder keep bounded memory (an actor collects at most
`actor.rollouts_ahead` rollouts with one weights version and none while the learner's
liveliness token is away, so nothing piles up behind the stopped learner); the launcher does not
take the stopped learner for hung; and training resumes once it continues: actors that see its
token come back at the version of their last rollout send that rollout again (before, a rollout
published while the learner was away was lost, and learner and actors then waited for each other
for good), and any rollout that still never reached it is counted (`dropped/lost`). The figures are printed (`-s`) and in
docs/reliability.md ("Back-pressure").
"""

from __future__ import annotations

import os
import signal
from collections import Counter

import pytest
from bus_run import RunUnderTest
from memory_watch import MemoryWatch

from actgen.envs.suite import get_suite
from actgen.message_sizes import embedding_dim, rollout_bytes, weights_bytes
from actgen.policy.build import make_policy

STOP_SECONDS = 60.0
BASELINE_SECONDS = 10.0
"""Memory is sampled this long in normal training before the stop, and again after the resume."""
OVERRIDES = (
    "embedding.method=ground_truth",  # the embedder is not what this test is about
    "ppo.total_env_steps=100000000",  # the test ends the run with a `finish` on the control key
    "ppo.rollout_steps=512",  # a rollout takes longer than the lease: the one collected when the learner stops goes out after its token went
    "actor.rollouts_ahead=1",  # as in the local presets: that one rollout is all an actor collects with the weights of the stop
    "bus.lease_ms=1000",  # the stopped learner's token goes after a second
    # Longer than the stop: the launcher must not kill and restart the stopped learner, whose token
    # stays away the whole minute (it would after 10 s by default); services wait as long for the launcher.
    "supervision.absence_grace_seconds=180",
    "evaluator.every_versions=1000000",
)
WEIGHTS_INBOX = 2
"""An actor's inbox of published weights (a ring: services/actor/service.py)."""
MARGIN_BYTES = 16 * 2**20
"""What a service's resident memory may wander by in a minute of its ordinary work (allocator,
interpreter, zenoh's transmission queues of 2 batches of 64 KiB per priority and link), over what its
queues can hold; the growth measured during the stop was 7.2 MiB at most (docs/reliability.md)."""


def held_by_an_actor(run) -> int:
    """The most an actor holds because the learner does not read: the rollouts it may collect with
    one version (sent or waiting to be sent) and a full inbox of weights."""
    suite = get_suite(run.env)
    spec = suite.spec(run)
    policy = make_policy(run, spec, embedding_dim(run))
    return run.actor.rollouts_ahead * rollout_bytes(run, spec, max(spec.head.param_dim, policy.param_width)) + WEIGHTS_INBOX * weights_bytes(policy)


def held_by_the_recorder(run) -> int:
    """The most the recorder holds because of the stop: every actor's share, and its open chunk."""
    return run.actor.actors * held_by_an_actor(run) + run.record.chunk_kb * 1024


def rollouts_published(run: RunUnderTest, actor: str, start: int) -> list[dict[str, float]]:
    """The metrics an actor published with each rollout, from its `start`-th metrics on."""
    return [entry for entry in run.history.get(("actor", actor), [])[start:] if "version" in entry]


@pytest.mark.slow  # three minutes or more on the shared 2-core machine: a minute's stop, and a run around it
@pytest.mark.timeout(900)
def test_a_stopped_learner_holds_nobody_up_and_training_resumes(tmp_path):
    run = RunUnderTest(tmp_path / "run", OVERRIDES)
    watch = MemoryWatch(run)
    actors = ("actor-0", "actor-1")
    try:
        run.wait_for(lambda: run.learner_version() >= 2 and all(run.latest(*name) for name in [("recorder", "0"), ("evaluator", "0"), *(("actor", a) for a in actors)]),
                     "every service at work")
        run.settle(lambda: False, BASELINE_SECONDS)
        config = run.run_dir.read_config()
        learner = run.pid("learner")
        updates = run.seen("learner")
        run.wait_for(lambda: run.seen("learner") > updates, "an update to stop the learner after")
        version_at_stop = run.learner_version()
        stats_at_stop = dict(run.latest("learner"))
        seen_at_stop = {actor: run.seen("actor", actor) for actor in actors}
        watch.phase = "stopped"
        os.kill(learner, signal.SIGSTOP)
        try:
            run.wait_for(lambda: ("learner", "0") not in run.alive, "the stopped learner's token to go")
            run.settle(lambda: False, STOP_SECONDS)
            during_stop = {actor: rollouts_published(run, actor, seen_at_stop[actor]) for actor in actors}
            seen_at_continue = {actor: run.seen("actor", actor) for actor in actors}
        finally:
            os.kill(learner, signal.SIGCONT)
        watch.phase = "after"
        run.wait_for(lambda: run.learner_version() > version_at_stop + 3, "updates after the learner continued")
        for actor in actors:
            run.wait_for(lambda: any(e["version"] > version_at_stop for e in rollouts_published(run, actor, seen_at_continue[actor])),
                         f"{actor} on weights newer than those of the stop")
        run.settle(lambda: False, BASELINE_SECONDS)
        watch.stop()
        resumed = run.latest("learner")
        print(f"\nlearner stopped {STOP_SECONDS:.0f} s at version {version_at_stop}; resumed to {run.learner_version()}")
        print("rollouts published during the stop:", {actor: len(entries) for actor, entries in during_stop.items()})
        print("learner's counts at the stop:", {k: v for k, v in stats_at_stop.items() if k.startswith(("dropped/", "rejected/"))},
              "after:", {k: v for k, v in resumed.items() if k.startswith(("dropped/", "rejected/"))})
        print(watch.table(("before", "stopped", "after")))
        limits = {**{f"actor/{actor}": held_by_an_actor(config) for actor in actors}, "recorder/0": held_by_the_recorder(config)}
        print("limits on the growth during the stop (MiB):", {label: round((limit + MARGIN_BYTES) / 2**20, 1) for label, limit in limits.items()})

        assert run.pid("learner") == learner and "learner restarted" not in run.output() and "learner stopped answering" not in run.output()
        for label, limit in limits.items():
            assert len(watch.pids(label)) == 1, f"{label} was restarted"
            for field in ("rss_bytes", "anon_bytes"):
                growth = watch.growth(label, "stopped", field)
                assert growth <= limit + MARGIN_BYTES, f"{label}'s {field} grew by {growth / 2**20:.1f} MiB while the learner was stopped"
        # Nobody collects ahead of a stopped learner: at most rollouts_ahead with each version it had published.
        for entries in during_stop.values():
            per_version = Counter(int(entry["version"]) for entry in entries)
            assert max(per_version, default=0) <= version_at_stop and max(per_version.values(), default=0) <= config.actor.rollouts_ahead, during_stop
        # What the learner never got is counted, and no more than was sent while it was stopped.
        lost = int(resumed.get("dropped/lost", 0)) - int(stats_at_stop.get("dropped/lost", 0))
        assert 0 <= lost <= sum(len(entries) for entries in during_stop.values())
        assert all(name.removeprefix("dropped/") in {"stale", "lost", "duplicate"} for name in resumed if name.startswith("dropped/"))
        assert not run.rejected("learner"), "the learner refused a genuine rollout"
        assert run.finish() == 0
    finally:
        watch.stop()
        run.close()
