"""Validates every few versions on the validation actions, keeps the best version, and when
training ends evaluates it on the test, validation and training actions (`results.json`): the
final validation runs episodes of its own, not those the best version was chosen by."""

from __future__ import annotations

import time

import numpy as np

from actgen.bus import schemas
from actgen.bus.codec import encode
from actgen.bus.node import POLL_SECONDS, Node
from actgen.config import RunConfig
from actgen.envs.suite import get_suite
from actgen.policy.evaluate import EvalReport, EvalResult, SplitEvaluator
from actgen.ppo.weights import PolicyWeights
from actgen.runs import RunDir
from actgen.splits import SPLIT_NAMES
from actgen.stages import StopRequested
from services.common import LearnerWeights, StageMetrics, fetch_embeddings, stoppable

FINAL_ORDER = ("test", "val", "train")


class EvaluatorService:
    def __init__(self, node: Node, run: RunConfig, run_dir: RunDir, instance: str):
        self.node, self.run_config, self.run_dir = node, run, run_dir
        self.started = time.time()

    def run(self) -> None:
        """Evaluate until the final evaluation is written or a stop (which may come during an evaluation)."""
        try:
            with stoppable(self.node):
                self._evaluate_until_final()
        except StopRequested:
            return

    def _evaluate_until_final(self) -> None:
        run, node = self.run_config, self.node
        # Subscribed before anything else, so that no version due for validation (version 0
        # included) is published before this evaluator listens.
        inbox = node.inbox(node.keys.weights, schemas.WEIGHTS, capacity=256)
        table = fetch_embeddings(node, get_suite(run.env).num_actions)
        if table is None:
            return
        self.evaluate = SplitEvaluator(run, table)
        self.learner = LearnerWeights(node, table.model_id, self.evaluate.policy_tensors())
        self.best = self.run_dir.saved_best()  # of an earlier start of this evaluator, so a restart keeps it
        self.evaluated = -1 if self.best is None else self.best[1]
        latest = node.wait_for(self.learner.fetch, "weights")
        due = [] if latest is None else [latest]
        asked_at = time.monotonic()
        while not node.check_stop():
            if self.learner.learner_restarted() and (latest := self.learner.fetch()) is not None:
                due.append(latest)
            due += self.learner.published(inbox)
            if not due and time.monotonic() - asked_at > run.evaluator.weights_refetch_seconds:
                asked_at = time.monotonic()
                due += self._served_final()
            due = [weights for weights in due if weights.final or weights.version % run.evaluator.every_versions == 0]
            if not due:
                node.publish_new_rejections(self.evaluated)
                time.sleep(POLL_SECONDS * 10)
                continue
            weights = due.pop(0)
            if weights.version > self.evaluated:
                self._validate(weights)
            if weights.final:
                self._final(weights.env_steps)
                return

    def _served_final(self) -> list[PolicyWeights]:
        """The learner's weights from its queryable if they are final: the learner serves its
        final weights until the run ends, so a publication of them that was refused or lost
        (`rejected/...` in the metrics) still ends the evaluation."""
        latest = self.learner.fetch()
        return [latest] if latest is not None and latest.final else []

    def _validate(self, weights: PolicyWeights) -> None:
        result = self.evaluate.select(weights.tensors, self.run_config.evaluator.val_episodes)
        self.evaluated = weights.version
        self._publish("val", "validation", weights.version, result)
        if self.best is None or result.score > self.best[0]:
            tensors = {name: np.array(array) for name, array in weights.tensors.items()}
            self.best = (result.score, weights.version, tensors)
            self.run_dir.save_best_weights(weights.version, tensors, result.score)

    def _final(self, env_steps: int) -> None:
        _, version, tensors = self.best
        results = {}
        for name in FINAL_ORDER:
            with stoppable(self.node, StageMetrics(self.node, version, prefix=f"final {name} ")):
                results[name] = self.evaluate(tensors, name, self.run_config.evaluator.final_episodes)
            self._publish(name, "final", version, results[name])
        run = self.run_config
        self.run_dir.write_results({
            "env": run.env, "method": run.method, "seed": run.seed, "config": run.preset, "metric": self.evaluate.suite.metric,
            "env_steps": env_steps, "wall_s": round(time.time() - self.started, 1), "best_version": version,
            "score": _per_split(results, "score"),
            "interval": self.evaluate.interval,
            "ci95": _per_split(results, "ci95"),
            "ci95_low": _per_split(results, "low"),
            "ci95_high": _per_split(results, "high"),
            "episodes": _per_split(results, "episodes"),
        })

    def _publish(self, split: str, phase: str, version: int, result: EvalResult) -> None:
        report = EvalReport.of(split, phase, version, self.evaluate.suite.metric, result)
        self.node.publisher(self.node.keys.eval(split), reliable=True).put(encode(schemas.EVAL, report.to_body()))
        self.node.publish_metrics(version, {f"{split}/score": result.score, f"{split}/ci95": result.ci95})


def _per_split(results: dict[str, EvalResult], field: str) -> dict[str, float]:
    """One figure of every split's result, rounded for results.json."""
    return {name: round(getattr(results[name], field), 4) for name in SPLIT_NAMES}
