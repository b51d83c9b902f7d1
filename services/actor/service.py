"""The actor's loop: pick up newer weights between rollouts, collect, publish."""

from __future__ import annotations

import logging
import time
import zlib
from enum import Enum

import numpy as np

from actgen.bus import schemas
from actgen.bus.codec import encode
from actgen.bus.node import POLL_SECONDS, Node
from actgen.config import RunConfig
from actgen.devices import resolve_device
from actgen.envs.suite import get_suite
from actgen.envs.vector import EpisodeSummary
from actgen.policy.agent import Agent
from actgen.policy.build import make_policy, policy_embeddings
from actgen.ppo.rollout import EpisodeReport, RolloutCollector, RolloutPacer
from actgen.ppo.weights import PolicyWeights
from actgen.record.episode_table import EpisodeTableWriter
from actgen.record.metrics_table import table_label
from actgen.runs import RunDir
from services.common import LearnerWeights, fetch_embeddings


log = logging.getLogger("actgen.actor")


class Pickup(Enum):
    """What looking for newer weights found."""

    LEARNER_AWAY = "the learner is gone or restarting"
    PUBLISHED = "only what was published was looked at"
    ASKED = "the learner's queryable was asked, as every actor.weights_refetch_seconds"
    RETURNED = "the learner's token came back within the same learner start, and its queryable was asked"


def actor_seed(run_seed: int, instance: str) -> int:
    """A seed of its own for each actor, stable across restarts."""
    return zlib.crc32(f"{run_seed}/{instance}".encode())


class ActorService:
    def __init__(self, node: Node, run: RunConfig, run_dir: RunDir, instance: str):
        self.node, self.run_config, self.instance = node, run, instance
        self.episode_table = EpisodeTableWriter(run_dir.episodes_table(table_label("actor", instance)))

    def run(self) -> None:
        run, node = self.run_config, self.node
        suite = get_suite(run.env)
        table = fetch_embeddings(node, suite.num_actions)
        if table is None:
            return
        self.env = suite.make_training_env(run, table, run.actor.envs_per_actor)
        seed = actor_seed(run.seed, self.instance)
        self.agent = Agent(make_policy(run, suite.spec(run), table.dim), policy_embeddings(run, table), resolve_device("cpu"), seed)
        self.model_id = table.model_id
        self.learner = LearnerWeights(node, self.model_id, {name: tensor.numpy() for name, tensor in self.agent.policy.state_dict().items()})
        self.weights = node.inbox(node.keys.weights, schemas.WEIGHTS, capacity=2, latest_only=True)
        self.version, self.final, self.latency = -1, False, 0.0
        self.learner_away = False
        self.pacer = RolloutPacer(1 if run.learner.sync else run.actor.rollouts_ahead)
        latest = node.wait_for(self.learner.fetch, "weights")
        if latest is None:
            return
        self._adopt(latest)
        try:
            self._loop(RolloutCollector(self.env, run.ppo.rollout_steps, self.instance, seed))
        finally:
            self.episode_table.close()
            self.env.close()

    def _loop(self, collector: RolloutCollector) -> None:
        node = self.node
        self.rollouts = node.publisher(node.keys.rollouts(self.instance), reliable=True)
        self.last_rollout: tuple[int, bytes] | None = None
        self.last_rollout_unsure = False
        """Whether the learner's token went and came back since the last rollout was sent: it may not have arrived."""
        self.resent = 0
        episodes = node.publisher(node.keys.episodes(self.instance))
        self.frames = node.publisher(node.keys.frames(self.instance))
        self.steps_taken = 0
        started, steps, collecting = time.perf_counter(), 0, 0.0
        while not node.check_stop():
            pickup = self._pick_up_weights(ask=time.monotonic() - self.adopted_at > self.run_config.actor.weights_refetch_seconds)
            if pickup is Pickup.LEARNER_AWAY:
                node.publish_new_rejections(collector.sequence)
                time.sleep(POLL_SECONDS)
                continue
            if self.final:
                break
            if not self.pacer.may_collect():
                self.last_rollout_unsure |= pickup is Pickup.RETURNED
                if self.last_rollout_unsure and pickup in (Pickup.RETURNED, Pickup.ASKED):
                    self._resend_last_rollout()
                time.sleep(POLL_SECONDS)
                continue
            collect_started = time.perf_counter()
            rollout, finished = collector.collect(self._act, self.version, self.model_id, self.learner.incarnation)
            collecting += time.perf_counter() - collect_started
            self.pacer.collected()
            self.last_rollout, self.last_rollout_unsure = (rollout.version, encode(schemas.ROLLOUT, rollout.to_body())), False
            self.rollouts.put(self.last_rollout[1])
            for episode in finished:
                episodes.put(encode(schemas.EPISODE, EpisodeReport(self.instance, self.version, episode).to_body()))
            self.episode_table.append(time.time(), self.version, finished)
            steps += rollout.env_steps
            elapsed = time.perf_counter() - started
            node.publish_metrics(collector.sequence, self._metrics(finished, steps / elapsed, 1.0 - collecting / elapsed))

    def _act(self, obs: np.ndarray, action_sets: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        choice, params, log_prob = self.agent.act(obs, action_sets)
        every = self.run_config.actor.frame_every
        if every and self.steps_taken % every == 0:
            self._send_frame(action_sets[0], int(choice[0]), params[0])
        self.steps_taken += 1
        return choice, params, log_prob

    def _pick_up_weights(self, ask: bool) -> Pickup:
        """Take newer weights if there are any, also from the learner's queryable if `ask` or the
        learner's token has just come back. While the learner is gone or restarting, nothing is
        collected: a rollout collected now would belong to a learner start that no longer exists."""
        if self.learner.learner_gone():
            if not self.learner_away:
                log.info("the learner's liveliness token went at version %d: waiting for it", self.version)
            self.learner_away = True
            return Pickup.LEARNER_AWAY
        offered, outcome = [], Pickup.PUBLISHED
        if ask:
            self.adopted_at = time.monotonic()
        returned = self.learner.learner_restarted()
        if ask or returned:
            previous = self.learner.incarnation
            latest = self.learner.fetch()
            if latest is None:
                return Pickup.LEARNER_AWAY
            if latest.incarnation != previous:
                self.version = -1
                self.last_rollout = None
            else:
                outcome = Pickup.RETURNED if returned else Pickup.ASKED
            if returned:
                log.info("the learner is back (start %s, version %d)", latest.incarnation, latest.version)
            self.learner_away = False
            offered.append(latest)
        offered += self.learner.published(self.weights, current_version=self.version)
        for weights in offered:
            if weights.version > self.version or (weights.final and weights.version == self.version):
                self._adopt(weights)  # a `finish` makes the current version final without an update
        return outcome

    def _resend_last_rollout(self) -> None:
        """The learner's token went and came back (a link or the router was down) and it still
        serves the version this actor's last rollout was collected for: that rollout may have been
        lost on the way (zenoh does not say), and the learner may be waiting for it. Send it again,
        now and at every refetch until newer weights come; a copy the learner already has is
        dropped there (`duplicate`)."""
        if self.last_rollout is not None and self.last_rollout[0] == self.version:
            self.rollouts.put(self.last_rollout[1])
            self.resent += 1
            log.info("sent the last rollout (version %d) again: it may have been lost while the learner was away", self.version)

    def _adopt(self, weights: PolicyWeights) -> None:
        if weights.version > self.version:
            self.pacer.adopt(self.version, weights.version)
        self.adopted_at = time.monotonic()
        self.agent.load_weights(weights.tensors)
        self.version = weights.version
        self.final = weights.final
        self.latency = max(0.0, time.time() - weights.published_at)

    def _send_frame(self, action_set: np.ndarray, choice: int, params: np.ndarray) -> None:
        """Env 0 as it is when the agent makes its choice, with the choice and the available set."""
        image = self.env.render(0)
        if image is None:
            return
        self.frames.put(encode(schemas.FRAME, {
            "actor": self.instance, "version": self.version, "env_index": 0, "step": self.steps_taken,
            "image": image, "action_set": action_set, "choice": choice, "params": params,
        }))

    def _metrics(self, finished: list[EpisodeSummary], steps_per_second: float, idle_fraction: float) -> dict[str, float]:
        """`idle_fraction`: of the time since the actor first had weights, the part not spent collecting."""
        values = {"steps_per_second": steps_per_second, "idle_fraction": idle_fraction, "version": float(self.version),
                  "weights_latency_ms": 1000.0 * self.latency,
                  "episodes": float(len(finished)), "rollouts_resent": float(self.resent)}
        if finished:
            values["episode_return"] = float(np.mean([e.episode_return for e in finished]))
            values["score"] = float(np.mean([e.score for e in finished]))
            values["episode_length"] = float(np.mean([e.length for e in finished]))
        return values
