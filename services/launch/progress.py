"""What the launcher hears of a run on the bus, and says of it on its console: the embedder's
stages (dataset chunks, epochs) and its embeddings, training with elapsed time, ETA and the best
validation so far, and the final evaluation split by split."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from actgen.bus import schemas
from actgen.bus.node import Node
from actgen.config import RunConfig

REPORT_EVERY_SECONDS = 10.0
"""How often a line says how far a stage that is under way has got."""
STAGE_PREFIX = "stage/"


def duration(seconds: float) -> str:
    """`seconds` as h:mm:ss or m:ss."""
    minutes, secs = divmod(int(round(seconds)), 60)
    hours, minutes = divmod(minutes, 60)
    return f"{hours}:{minutes:02d}:{secs:02d}" if hours else f"{minutes}:{secs:02d}"


@dataclass
class Stage:
    done: int = 0
    total: int = 0
    reported_at: float = -float("inf")
    reported_done: int = -1


@dataclass
class Training:
    """The learner's latest metrics and the validations heard so far."""

    learner: dict[str, float] = field(default_factory=dict)
    validations: list[tuple[int, float]] = field(default_factory=list)
    first_heard: tuple[float, float] | None = None
    """(monotonic seconds, env steps) of the learner's first metrics: where the ETA's rate starts."""

    def best_validation(self) -> tuple[int, float] | None:
        """(version, score) of the best validation (the earliest of equal ones, as the evaluator keeps)."""
        if not self.validations:
            return None
        return max(self.validations, key=lambda validation: (validation[1], -validation[0]))

    def eta_seconds(self, total_env_steps: int, now: float) -> float | None:
        if self.first_heard is None:
            return None
        since, first_steps = self.first_heard
        steps = self.learner.get("env_steps", 0.0)
        if steps <= first_steps or now <= since:
            return None
        return max(0.0, total_env_steps - steps) / ((steps - first_steps) / (now - since))


def stage_values(values: dict[str, float]) -> dict[str, Stage]:
    """The stages in one metrics message of `StageMetrics` (services.common), by name."""
    stages: dict[str, Stage] = {}
    for key, value in values.items():
        if key.startswith(STAGE_PREFIX) and key.endswith("/done"):
            name = key[len(STAGE_PREFIX):-len("/done")]
            stages[name] = Stage(int(value), int(values.get(f"{STAGE_PREFIX}{name}/total", 0)))
    return stages


class RunProgress:
    """Follows a run's metrics and evaluations on the bus (`poll`, from the launcher's loop) and
    prints what a user waiting at the console wants to know; `quiet` prints nothing."""

    def __init__(self, node: Node, run: RunConfig, training: Training, quiet: bool):
        self.node = node
        self.run = run
        self.quiet = quiet
        self.training = training
        self.started = time.monotonic()
        self._learner = node.inbox(node.keys.metrics("learner", "*"), schemas.METRICS, capacity=64, latest_only=True)
        self._workers = node.inbox(node.keys.metrics("embedder", "*"), schemas.METRICS, capacity=256, latest_only=True)
        self._evaluator = node.inbox(node.keys.metrics("evaluator", "*"), schemas.METRICS, capacity=256, latest_only=True)
        self._evals = node.inbox(node.keys.eval(), schemas.EVAL, capacity=256)
        self._stages: dict[str, Stage] = {}
        self._embeddings_announced = False
        self._last_training_line = 0.0
        self._last_step_printed = False

    def poll(self) -> None:
        now = time.monotonic()
        for _, body in self._workers.drain():
            self._hear_embedder(body["values"], now)
        for _, body in self._learner.drain():
            self._hear_learner(body, now)
        self._print_training(now)
        for _, body in self._evaluator.drain():
            self._hear_stages("evaluator", body["values"], now, say_end=False)  # the split's result says it
        for _, body in self._evals.drain():
            self._hear_evaluation(body)

    def learner_version(self) -> int:
        return int(self.training.learner.get("version", 0))

    def training_line(self, now: float) -> str:
        learner = self.training.learner
        total = self.run.ppo.total_env_steps
        line = (f"[{learner.get('env_steps', 0.0) / total:6.1%}] version {int(learner['version'])}, {int(learner.get('env_steps', 0)):,} env steps, "
                f"{learner.get('steps_per_second', 0):,.0f} steps/s, {duration(now - self.started)} elapsed")
        eta = self.training.eta_seconds(total, now)
        if eta is not None:
            line += f", ETA {duration(eta)}"
        if self.training.validations:
            version, score = self.training.validations[-1]
            best_version, best_score = self.training.best_validation()
            line += f", validation {score:.3f} at version {version} (best {best_score:.3f} at version {best_version})"
        return line

    def _hear_embedder(self, values: dict[str, float], now: float) -> None:
        self._hear_stages("embedder", values, now)
        if "actions" in values and not self._embeddings_announced:
            self._embeddings_announced = True
            self._print(f"embedder: embeddings ready ({int(values['actions'])} actions, dimension {int(values['dim'])}); training starts")

    def _hear_learner(self, body: dict, now: float) -> None:
        # Merged, not replaced: between updates the learner publishes only its rejection counts
        # (hostile traffic), which must not wipe its env steps from the console.
        self.training.learner = self.training.learner | body["values"] | {"version": float(body["step"])}
        if self.training.first_heard is None and "env_steps" in body["values"]:
            self.training.first_heard = (now, body["values"]["env_steps"])

    def _print_training(self, now: float) -> None:
        """A training line every REPORT_EVERY_SECONDS, and one at its last step (none after it)."""
        finished = self.training.learner.get("env_steps", 0.0) >= self.run.ppo.total_env_steps
        if self.training.learner and not self._last_step_printed and (finished or now - self._last_training_line >= REPORT_EVERY_SECONDS):
            self._last_training_line, self._last_step_printed = now, finished
            self._print(self.training_line(now))

    def _hear_stages(self, service: str, values: dict[str, float], now: float, say_end: bool = True) -> None:
        for name, heard in stage_values(values).items():
            stage = self._stages.setdefault(f"{service}: {name}", Stage())
            stage.done, stage.total = heard.done, heard.total
            new = stage.reported_done < 0
            ended = say_end and stage.done >= stage.total and stage.reported_done < stage.total
            if new or ended or (stage.done != stage.reported_done and now - stage.reported_at >= REPORT_EVERY_SECONDS):
                stage.reported_at, stage.reported_done = now, stage.done
                self._print(f"{service}: {name.replace('_', ' ')} {stage.done}/{stage.total}")

    def _hear_evaluation(self, body: dict) -> None:
        if body["phase"] == "final":
            self._print(f"final evaluation of version {body['version']}: {body['split']} {body['metric']} {body['score']:.3f} "
                        f"± {body['ci95']:.3f} over {body['episodes']} episodes")
        elif body["split"] == "val":
            self.training.validations.append((body["version"], body["score"]))

    def _print(self, line: str) -> None:
        if not self.quiet:
            print(line if line.startswith("[") else f"actgen: {line}", flush=True)
