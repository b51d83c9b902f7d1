"""The learner's loop: gather rollouts, drop stale ones, update, publish weights, checkpoint."""

from __future__ import annotations

import logging
import secrets
import time
from collections import Counter

import numpy as np
import torch

from actgen.bus import schemas
from actgen.bus.codec import Context, encode
from actgen.bus.node import POLL_SECONDS, Node
from actgen.config import RunConfig
from actgen.devices import resolve_device
from actgen.envs.suite import get_suite
from actgen.policy.build import make_policy, policy_embeddings
from actgen.ppo.batching import ActorPresence, BatchRule
from actgen.ppo.learner import PPOLearner, UpdateReport
from actgen.ppo.rollout import Rollout
from actgen.ppo.weights import PolicyWeights
from actgen.runs import RunDir
from services.common import fetch_embeddings

log = logging.getLogger("actgen.learner")


class LearnerService:
    def __init__(self, node: Node, run: RunConfig, run_dir: RunDir, instance: str):
        self.node, self.run_config, self.run_dir = node, run, run_dir
        self.checkpoint = run_dir.learner_checkpoint
        self.incarnation = secrets.token_hex(8)
        self.finished_early = False
        self.producers: set[str] = set()
        """Actors that have delivered a rollout this start (sync mode waits for those alive)."""
        self.received: Counter[str] = Counter()
        self.used: Counter[str] = Counter()
        """Per actor, this start: rollouts that passed the checks, and those trained on."""
        self.batching = BatchRule.of(run)

    def run(self) -> None:
        suite = get_suite(self.run_config.env)
        table = fetch_embeddings(self.node, suite.num_actions)
        if table is None:
            return
        self.spec = suite.spec(self.run_config)
        self.training_actions = np.zeros(suite.num_actions, dtype=bool)
        self.training_actions[table.splits.train] = True
        policy = make_policy(self.run_config, self.spec, table.dim)
        self.learner = PPOLearner(policy, torch.from_numpy(policy_embeddings(self.run_config, table)), self.run_config, resolve_device(self.run_config.ppo.device))
        if self.checkpoint.exists():
            self.learner.load_checkpoint(self.checkpoint)
            log.info("learner start %s: resumed from %s at version %d, %d env steps", self.incarnation, self.checkpoint,
                     self.learner.version, self.learner.env_steps)
        else:
            log.info("learner start %s: from scratch", self.incarnation)
        self.model_id = table.model_id
        self.weights_publisher = self.node.publisher(self.node.keys.weights, reliable=True)
        self.weights_server = self.node.serve_latest(self.node.keys.weights)
        self._publish_weights()
        self._loop()

    def _loop(self) -> None:
        rollouts = self.node.inbox(self.node.keys.rollouts(), schemas.ROLLOUT, capacity=1024)
        actors = self.node.watch("actor")
        seen_alive: set[str] = set()
        started, started_steps = time.perf_counter(), self.learner.env_steps
        while not self.node.check_stop():
            for _, body in rollouts.drain(self._rollout_context()):
                self.producers.add(body["actor"])
                self.received[body["actor"]] += 1
                self.learner.offer(Rollout.from_body(body))
            alive = actors.poll()
            if alive != seen_alive:
                log.info("live actors: %s", ", ".join(sorted(alive)) or "none")
                seen_alive = set(alive)
            if self.node.finish_requested and not self.finished_early and not self.learner.finished:
                self._finish_early()
            presence = ActorPresence(alive=alive, departed=set(actors.departed), producers=self.producers)
            batch_rollouts = self.batching.rollouts(presence)
            pending = [(rollout.actor, rollout.version) for rollout in self.learner.pending]
            if self._finished() or not self.batching.ready(pending, self.learner.version, presence):
                self.node.publish_new_rejections(self.learner.version)
                time.sleep(POLL_SECONDS)
                continue
            update_started = time.perf_counter()
            report = self.learner.update(batch_rollouts)
            update_seconds = time.perf_counter() - update_started
            if report.stats["skipped_minibatches"]:
                log.warning("version %d: %d minibatches skipped, their loss or gradient not finite", report.version, report.stats["skipped_minibatches"])
            self.used.update(report.actors)
            if report.version % self.run_config.learner.checkpoint_every == 0 or self._finished():
                self.learner.save_checkpoint(self.checkpoint)
            self._publish_weights()
            consumed = report.env_steps - started_steps
            self._publish_metrics(report, consumed / (time.perf_counter() - started), update_seconds, len(alive))

    def _finished(self) -> bool:
        return self.learner.finished or self.finished_early

    def _finish_early(self) -> None:
        """End training with the current weights (a `finish` on the control key)."""
        log.info("finishing early at version %d, %d env steps, as asked on the control key", self.learner.version, self.learner.env_steps)
        self.finished_early = True
        self.learner.save_checkpoint(self.checkpoint)
        self._publish_weights()

    def _rollout_context(self) -> Context:
        return Context(
            num_actions=len(self.learner.embeddings),
            observation_shape=tuple(self.spec.observation_space.shape),
            observation_dtype=self.spec.observation_space.dtype.name,
            current_version=self.learner.version,
            model_id=self.model_id,
            incarnation=self.incarnation,
            rollout_shape=(self.run_config.ppo.rollout_steps, self.run_config.actor.envs_per_actor),
            set_size=self.spec.set_size,
            allowed_actions=self.training_actions,
            stop_choice=self.spec.head.stop_choice,
            param_dim=self.learner.policy.param_width,
        )

    def _publish_weights(self) -> None:
        weights = PolicyWeights(incarnation=self.incarnation, version=self.learner.version, model_id=self.model_id, env_steps=self.learner.env_steps,
                                final=self._finished(), published_at=time.time(), tensors=self.learner.weights())
        payload = encode(schemas.WEIGHTS, weights.to_body())
        self.weights_server.update(payload)
        self.weights_publisher.put(payload)

    def _publish_metrics(self, report: UpdateReport, steps_per_second: float, update_seconds: float, actors: int) -> None:
        lags = report.lags or [0]
        values = {
            **report.stats,
            "env_steps": float(report.env_steps),
            "steps_per_second": steps_per_second,
            "update_seconds": update_seconds,
            "update_seconds_per_1000_steps": 1000.0 * update_seconds / report.batch_env_steps,
            "lag_min": float(min(lags)),
            "lag_mean": float(np.mean(lags)),
            "lag_max": float(max(lags)),
            "rollouts": float(report.rollouts),
            "live_actors": float(actors),
            **{f"dropped/{reason}": float(count) for reason, count in self.learner.dropped.items()},
            **{f"received/{actor}": float(count) for actor, count in self.received.items()},
            **{f"used/{actor}": float(count) for actor, count in self.used.items()},
        }
        self.node.publish_metrics(report.version, values)
