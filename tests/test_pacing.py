"""The actors' pacing (actgen.ppo.rollout.RolloutPacer): the learner trains on one rollout per actor
and version, so an actor collects one per newer version, never more than `rollouts_ahead` ahead."""

from __future__ import annotations

import pytest

from actgen.config import ActorConfig
from actgen.ppo.rollout import RolloutPacer


def collect_all(pacer: RolloutPacer) -> int:
    collected = 0
    while pacer.may_collect():
        pacer.collected()
        collected += 1
    return collected


@pytest.mark.parametrize("ahead", [1, 2], ids=["waits-for-every-version", "collects-the-next-during-the-update"])
def test_an_actor_collects_its_turns_ahead_then_one_rollout_per_newer_version(ahead):
    pacer = RolloutPacer(ahead)
    pacer.adopt(-1, 0)
    assert collect_all(pacer) == ahead
    for version in range(1, 5):
        pacer.adopt(version - 1, version)
        assert collect_all(pacer) == 1


def test_versions_missed_give_no_more_than_the_turns_ahead():
    pacer = RolloutPacer(ahead=2)
    pacer.adopt(-1, 0)
    pacer.collected()
    pacer.adopt(0, 7)  # six versions were published while this actor was slow
    assert collect_all(pacer) == 2


def test_a_new_learner_start_gives_every_turn_again():
    pacer = RolloutPacer(ahead=2)
    pacer.adopt(-1, 40)
    assert collect_all(pacer) == 2
    pacer.adopt(-1, 12)  # the learner restarted from an older checkpoint
    assert collect_all(pacer) == 2


def test_configs_saved_with_the_old_name_load_with_the_same_pacing():
    assert ActorConfig.model_validate({"rollouts_per_version": 1}).rollouts_ahead == 1
    assert ActorConfig.model_validate({"rollouts_ahead": 2}).rollouts_ahead == 2
