"""Long library work reports its progress and stops between two units when its caller asks
(actgen.stages), keeping what it finished; the launcher's console lines built from that progress."""

from __future__ import annotations

import re
import time

import numpy as np
import pytest
import torch

from actgen.bus import schemas
from actgen.bus.codec import encode
from actgen.bus.node import Node
from actgen.bus.session import open_session
from actgen.config import BusConfig, EmbeddingConfig, load_config
from actgen.datasets import Manifest, dataset_exists, generate
from actgen.embedding.hvae import ElboTerms
from actgen.embedding.train import EmbedderTrainer
from actgen.stages import StopRequested, advance, watching
from services.common import StageMetrics
from services.launch.progress import RunProgress, Training, duration, stage_values
from services.launch.supervise import log_tail


def constant_chunk(ids: np.ndarray) -> np.ndarray:
    return np.repeat(ids[:, None, None].astype(np.uint8), 2, axis=1)


MANIFEST = Manifest(env="test", kind="trajectory", num_actions=10, samples_per_action=2, sample_shape=(1,), dtype="uint8", seed=0, chunk_actions=2)


def test_outside_a_watcher_advance_does_nothing():
    advance("anything", 1, 2)


def test_a_dataset_stops_after_the_chunk_in_progress_and_a_second_call_finishes_it(tmp_path):
    heard: list[tuple[str, int, int]] = []
    with pytest.raises(StopRequested), watching(lambda: len(heard) >= 3, lambda *report: heard.append(report)):
        generate(tmp_path, MANIFEST, constant_chunk, progress=False)
    assert heard == [("trajectory dataset", 0, 5), ("trajectory dataset", 1, 5), ("trajectory dataset", 2, 5)]
    assert sorted(path.name for path in tmp_path.glob("chunk-*.npy")) == ["chunk-00000.npy", "chunk-00001.npy"]
    assert not dataset_exists(tmp_path)
    dataset = generate(tmp_path, MANIFEST, constant_chunk, progress=False)
    assert dataset_exists(tmp_path) and dataset.samples(9).tolist() == [[9], [9]]


class Linear(torch.nn.Module):
    """The least an EmbedderTrainer trains: a loss from a batch."""

    def __init__(self):
        super().__init__()
        self.weight = torch.nn.Parameter(torch.ones(1))

    def elbo_terms(self, batch: torch.Tensor, dataset_size: int) -> ElboTerms:
        zero = torch.zeros(())
        return ElboTerms(reconstruction=-(self.weight * batch).pow(2).mean(), kl_action=zero, kl_instance=zero)


def test_embedder_training_stops_between_batches_and_resumes_from_its_last_checkpoint(tmp_path):
    config = EmbeddingConfig(epochs=5, batch_actions=2, samples_per_action=2, checkpoint_every=1, ema_decay=0.0)
    data = torch.arange(4 * 3, dtype=torch.float32).reshape(4, 3, 1)

    def trainer() -> EmbedderTrainer:
        return EmbedderTrainer(Linear(), data, config, hierarchical=True, seed=0, checkpoint=tmp_path / "checkpoint.pt", fingerprint="test")

    epochs: list[int] = []
    with pytest.raises(StopRequested), watching(lambda: epochs[-1:] == [2], lambda stage, done, total: epochs.append(done)):
        trainer().run(progress=False)
    assert epochs == [0, 1, 2] and torch.load(tmp_path / "checkpoint.pt", weights_only=True)["epoch"] == 2
    assert trainer().run(progress=False).epochs == 5


def test_stage_metrics_read_back_by_name():
    values = {"stage/hvae_epochs/done": 3.0, "stage/hvae_epochs/total": 50.0, "actions": 8.0}
    assert {name: (stage.done, stage.total) for name, stage in stage_values(values).items()} == {"hvae_epochs": (3, 50)}


def test_training_eta_and_best_validation():
    training = Training(learner={"env_steps": 3000.0}, validations=[(0, 0.2), (4, 0.5), (8, 0.5), (12, 0.4)], first_heard=(100.0, 1000.0))
    assert training.best_validation() == (4, 0.5)  # the earliest of equal scores, as the evaluator keeps
    assert training.eta_seconds(total_env_steps=11000, now=110.0) == pytest.approx(40.0)  # 200 steps/s, 8,000 to go
    assert Training().eta_seconds(1000, 5.0) is None
    assert (duration(75), duration(3725)) == ("1:15", "1:02:05")


def test_a_dead_services_message_shows_the_end_of_its_log(tmp_path):
    log = tmp_path / "actor-0.log"
    log.write_text("".join(f"line {i}\n" for i in range(20)))
    assert log_tail(log).splitlines() == [f"    | line {i}" for i in range(12, 20)]
    assert log_tail(tmp_path / "missing.log") == f"    | (no log at {tmp_path / 'missing.log'})"


def console_lines(console: RunProgress, capsys, until: str) -> list[str]:
    """What `console` prints as it polls, until a line contains `until` (or 30 s have passed)."""
    printed = ""
    deadline = time.monotonic() + 30
    while until not in printed and time.monotonic() < deadline:
        console.poll()
        printed += capsys.readouterr().out
        time.sleep(0.01)
    return printed.splitlines()


def test_the_console_relays_the_embedders_stages_training_and_the_final_evaluation(capsys):
    run = load_config("gridworld", "smoke")
    with open_session(BusConfig()) as session:
        nodes = launcher, embedder, learner, evaluator = [Node(session, "console-test", name, "0") for name in ("launcher", "embedder", "learner", "evaluator")]
        console = RunProgress(launcher, run, Training(), quiet=False)
        stages = StageMetrics(embedder)
        for done in range(3):
            stages("hvae epochs", done, 2)
        embedder.publish_metrics(0, {"actions": 8.0, "dim": 4.0})
        learner.publish_metrics(5, {"env_steps": float(run.ppo.total_env_steps), "steps_per_second": 900.0})
        final_test = StageMetrics(evaluator, 5, prefix="final test ")
        for done in (3, 64):
            final_test("evaluation episodes", done, 64)
        lines = console_lines(console, capsys, until="episodes 3/64")
        final = {"split": "test", "phase": "final", "version": 5, "metric": "success", "episodes": 64, "score": 0.5, "ci95": 0.1, "episode_return": 1.0}
        evaluator.publisher(evaluator.keys.eval("test"), reliable=True).put(encode(schemas.EVAL, final))
        lines += console_lines(console, capsys, until="over 64 episodes")
        for node in nodes:
            node.close()
    assert lines[:3] == ["actgen: embedder: hvae epochs 0/2", "actgen: embedder: hvae epochs 2/2",
                         "actgen: embedder: embeddings ready (8 actions, dimension 4); training starts"]
    assert re.fullmatch(r"\[100\.0%\] version 5, 4,096 env steps, 900 steps/s, 0:0\d elapsed", lines[3])
    assert lines[4:] == ["actgen: evaluator: final test evaluation episodes 3/64",
                         "actgen: final evaluation of version 5: test success 0.500 ± 0.100 over 64 episodes"]


def test_the_learners_rejection_counts_between_updates_leave_its_progress_on_the_console():
    run = load_config("gridworld", "smoke")
    training = Training()
    with open_session(BusConfig()) as session:
        launcher, learner = Node(session, "console-test", "launcher", "0"), Node(session, "console-test", "learner", "0")
        console = RunProgress(launcher, run, training, quiet=True)
        learner.publish_metrics(3, {"env_steps": 2048.0, "steps_per_second": 900.0})
        learner.publish_metrics(3, {"rejected/malformed": 7.0})  # what `publish_new_rejections` sends
        deadline = time.monotonic() + 30
        while "rejected/malformed" not in training.learner and time.monotonic() < deadline:
            console.poll()
            time.sleep(0.01)
        for node in (launcher, learner):
            node.close()
    assert training.learner["env_steps"] == 2048.0 and training.learner["rejected/malformed"] == 7.0
    assert "2,048 env steps" in console.training_line(time.monotonic())
