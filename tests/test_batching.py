"""The learner's batch rule, on hand-made moments of a run: sync mode waits for a rollout of the
current version from every actor it expects and no other; by default a batch is one rollout per
live actor, at most one per configured actor, or a fixed number."""

from __future__ import annotations

from actgen.ppo.batching import ActorPresence, BatchRule

SYNC = BatchRule(sync=True, actors=3, rollouts_per_update=0)
ASYNC = BatchRule(sync=False, actors=3, rollouts_per_update=0)
EVERYONE = {"actor-0", "actor-1", "actor-2"}
STEADY = ActorPresence(alive=EVERYONE, departed=set(), producers=EVERYONE)


def test_sync_waits_for_every_live_producer_at_the_current_version():
    assert not SYNC.ready([("actor-0", 4), ("actor-1", 4)], 4, STEADY)
    assert not SYNC.ready([("actor-0", 4), ("actor-1", 4), ("actor-2", 3)], 4, STEADY)  # actor-2's is of the last version
    assert SYNC.ready([("actor-0", 4), ("actor-1", 4), ("actor-2", 3), ("actor-2", 4)], 4, STEADY)


def test_sync_waits_for_configured_actors_that_have_not_delivered_yet():
    starting = ActorPresence(alive={"actor-0"}, departed=set(), producers={"actor-0"})
    assert not SYNC.ready([("actor-0", 0)], 0, starting)
    assert SYNC.ready([("actor-0", 0), ("actor-1", 0), ("actor-2", 0)], 0, starting)


def test_sync_goes_on_without_an_actor_that_has_gone():
    one_gone = ActorPresence(alive={"actor-0", "actor-1"}, departed={"actor-2"}, producers=EVERYONE)
    assert SYNC.ready([("actor-0", 7), ("actor-1", 7)], 7, one_gone)
    assert not SYNC.ready([("actor-0", 7)], 7, one_gone)


def test_sync_waits_again_for_an_actor_that_came_back():
    back = ActorPresence(alive=EVERYONE, departed={"actor-2"}, producers=EVERYONE)
    assert not SYNC.ready([("actor-0", 7), ("actor-1", 7)], 7, back)
    assert SYNC.ready([("actor-0", 7), ("actor-1", 7), ("actor-2", 7)], 7, back)


def test_sync_ignores_a_stranger_that_never_delivered():
    stranger = ActorPresence(alive=EVERYONE | {"intruder"}, departed=set(), producers=EVERYONE)
    assert SYNC.ready([("actor-0", 2), ("actor-1", 2), ("actor-2", 2)], 2, stranger)


def test_sync_never_updates_on_nothing():
    everyone_gone = ActorPresence(alive=set(), departed=EVERYONE, producers=EVERYONE)
    assert not SYNC.ready([], 5, everyone_gone)
    assert SYNC.rollouts(everyone_gone) is None


def test_by_default_a_batch_is_one_rollout_per_live_actor():
    two_alive = ActorPresence(alive={"actor-0", "actor-1"}, departed=set(), producers=EVERYONE)
    assert ASYNC.rollouts(two_alive) == 2
    assert not ASYNC.ready([("actor-0", 3)], 5, two_alive)
    assert ASYNC.ready([("actor-0", 3), ("actor-0", 4)], 5, two_alive)  # any versions, any actors


def test_by_default_a_batch_is_at_most_one_rollout_per_configured_actor_and_at_least_one():
    crowded = ActorPresence(alive=EVERYONE | {"late-0", "late-1"}, departed=set(), producers=EVERYONE)
    assert ASYNC.rollouts(crowded) == 3
    alone = ActorPresence(alive=set(), departed=EVERYONE, producers=EVERYONE)
    assert ASYNC.rollouts(alone) == 1
    assert ASYNC.ready([("actor-1", 0)], 0, alone)


def test_a_fixed_batch_ignores_who_is_alive():
    fixed = BatchRule(sync=False, actors=3, rollouts_per_update=5)
    assert fixed.rollouts(STEADY) == 5
    assert not fixed.ready([("actor-0", 1)] * 4, 1, STEADY)
    assert fixed.ready([("actor-0", 1)] * 5, 1, STEADY)
