"""When the learner updates, and on how many rollouts: the batch rule, from who delivered what.

By default an update takes a fixed number of rollouts, or one per live actor, in whatever order
they came. In sync mode (`learner.sync`) it waits for a rollout of the current version from every
actor that is expected: no policy lag, and with a fixed seed the same updates as in-process.
"""

from __future__ import annotations

from collections.abc import Iterable, Set
from dataclasses import dataclass

from actgen.config import RunConfig


@dataclass(frozen=True)
class ActorPresence:
    """What the learner knows of the actors at one moment."""

    alive: Set[str]
    """Actors whose liveliness token is up."""
    departed: Set[str]
    """Actors whose token has gone at least once (they may be back)."""
    producers: Set[str]
    """Actors that have delivered a rollout to this start of the learner."""

    def gone(self) -> Set[str]:
        """Producers that have gone and not come back."""
        return (self.departed - self.alive) & self.producers


@dataclass(frozen=True)
class BatchRule:
    """A run's rule for when the learner has a batch (see the module's docstring)."""

    sync: bool
    actors: int
    """Actors the run is configured with."""
    rollouts_per_update: int
    """A fixed batch (0: one rollout per live actor)."""

    @classmethod
    def of(cls, run: RunConfig) -> BatchRule:
        return cls(sync=run.learner.sync, actors=run.actor.actors, rollouts_per_update=run.learner.rollouts_per_update)

    def rollouts(self, presence: ActorPresence) -> int | None:
        """Rollouts per update: a fixed number; by default one per live actor, at most one per
        configured actor (an actor that may collect only one rollout per version could otherwise
        never fill the batch of a hung one); in sync mode (None) all those of the current version."""
        if self.sync:
            return None
        if self.rollouts_per_update:
            return self.rollouts_per_update
        return max(1, min(self.actors, len(presence.alive)))

    def ready(self, pending: Iterable[tuple[str, int]], version: int, presence: ActorPresence) -> bool:
        """Whether the rollouts waiting, (actor, version) of each in arrival order, make a batch
        for the learner at `version`."""
        pending = list(pending)
        if not self.sync:
            return len(pending) >= self.rollouts(presence)
        # Every configured actor, less those that have gone and not come back; a token of an
        # actor that has never delivered a rollout (a stranger's, say) is not waited for.
        current = {actor for actor, made_with in pending if made_with == version}
        expected = self.actors - len(presence.gone())
        waited_for = presence.alive & presence.producers
        return bool(waited_for | current) and waited_for <= current and len(current) >= expected
