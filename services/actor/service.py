"""The actor's loop: pick up newer weights between rollouts, collect, publish."""

from __future__ import annotations

import logging
import time
import zlib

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
from actgen.ppo.rollout import EpisodeReport, RolloutCollector
from actgen.ppo.weights import PolicyWeights
from actgen.runs import RunDir
from services.common import LearnerWeights, fetch_embeddings

log = logging.getLogger("actgen.actor")


def actor_seed(run_seed: int, instance: str) -> int:
    """A seed of its own for each actor, stable across restarts."""
    return zlib.crc32(f"{run_seed}/{instance}".encode())


class ActorService:
    def __init__(self, node: Node, run: RunConfig, run_dir: RunDir, instance: str):
        self.node, self.run_config, self.instance = node, run, instance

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
        latest = node.wait_for(self.learner.fetch, "weights")
        if latest is None:
            return
        self._adopt(latest)
        self._loop(RolloutCollector(self.env, run.ppo.rollout_steps, self.instance, seed))
        self.env.close()

    def _loop(self, collector: RolloutCollector) -> None:
        node = self.node
        rollouts = node.publisher(node.keys.rollouts(self.instance), reliable=True)
        episodes = node.publisher(node.keys.episodes(self.instance))
        self.frames = node.publisher(node.keys.frames(self.instance))
        self.steps_taken = 0
        per_version = 1 if self.run_config.learner.sync else self.run_config.actor.rollouts_per_version
        self.collected_version, collected = -1, 0
        started, steps = time.perf_counter(), 0
        while not node.check_stop():
            if not self._pick_up_weights(ask=time.monotonic() - self.adopted_at > self.run_config.actor.weights_refetch_seconds):
                node.publish_new_rejections(collector.sequence)
                time.sleep(POLL_SECONDS)
                continue
            if self.final:
                break
            if self.version == self.collected_version and collected >= per_version:
                time.sleep(POLL_SECONDS)
                continue
            rollout, finished = collector.collect(self._act, self.version, self.model_id, self.learner.incarnation)
            collected = collected + 1 if rollout.version == self.collected_version else 1
            self.collected_version = rollout.version
            rollouts.put(encode(schemas.ROLLOUT, rollout.to_body()))
            for episode in finished:
                episodes.put(encode(schemas.EPISODE, EpisodeReport(self.instance, self.version, episode).to_body()))
                node.keep_in_table(self.version, {"episode/return": episode.episode_return, "episode/score": episode.score,
                                                  "episode/length": float(episode.length)})
            steps += rollout.env_steps
            node.publish_metrics(collector.sequence, self._metrics(finished, steps / (time.perf_counter() - started)))

    def _act(self, obs: np.ndarray, action_sets: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        choice, params, log_prob = self.agent.act(obs, action_sets)
        every = self.run_config.actor.frame_every
        if every and self.steps_taken % every == 0:
            self._send_frame(action_sets[0], int(choice[0]), params[0])
        self.steps_taken += 1
        return choice, params, log_prob

    def _pick_up_weights(self, ask: bool) -> bool:
        """Take newer weights if there are any, also from the learner's queryable if `ask`; False
        while the learner is gone or restarting (a rollout collected now would belong to a learner
        start that no longer exists).

        Once the learner is back, this version's rollouts are collected anew: those published
        while its token was away reached no learner (zenoh delivers to the subscribers there are),
        and if the learner came back from a stop with the same weights, it would wait for them
        while the actor, its quota for the version spent, waited for newer weights."""
        if self.learner.learner_gone():
            return False
        offered = []
        if ask:
            self.adopted_at = time.monotonic()
        returned = self.learner.learner_restarted()
        if ask or returned:
            previous = self.learner.incarnation
            latest = self.learner.fetch()
            if latest is None:
                return False
            if latest.incarnation != previous:
                self.version = -1
            if returned or latest.incarnation != previous:
                log.info("the learner's token is back (start %s, version %d): collecting anew", latest.incarnation, latest.version)
                self.collected_version = -1
            offered.append(latest)
        offered += self.learner.published(self.weights, current_version=self.version)
        for weights in offered:
            if weights.version > self.version:
                self._adopt(weights)
        return True

    def _adopt(self, weights: PolicyWeights) -> None:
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

    def _metrics(self, finished: list[EpisodeSummary], steps_per_second: float) -> dict[str, float]:
        values = {"steps_per_second": steps_per_second, "version": float(self.version), "weights_latency_ms": 1000.0 * self.latency,
                  "episodes": float(len(finished))}
        if finished:
            values["episode_return"] = float(np.mean([e.episode_return for e in finished]))
            values["score"] = float(np.mean([e.score for e in finished]))
            values["episode_length"] = float(np.mean([e.length for e in finished]))
        return values
