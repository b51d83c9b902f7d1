"""Every way a distributed run can be stopped leaves no process of it behind and keeps what it
wrote: one interrupt, a second one during the stop, SIGTERM to the whole process group while the
embedder trains (as `timeout` sends it), and SIGKILL of the launcher followed by a relaunch.

Each test runs the smoke preset as real processes (tests/bus_run.py) and follows every process
the launcher started, and the processes those started, through /proc."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import time
from pathlib import Path

import pytest
import torch
from bus_run import POLL_SECONDS, WAIT_SECONDS, RunUnderTest, child_processes

from actgen.datasets import dataset_exists
from actgen.ppo.learner import load_checkpoint_state
from services.launch.stopping import processes_started_by

TRAINING_OVERRIDES = (
    "actor.actors=1",  # fewer processes to start on a busy machine
    "embedding.method=ground_truth",
    "ppo.total_env_steps=100000000",  # trains until it is stopped
    "learner.checkpoint_every=1",
    "evaluator.every_versions=1000000",
)
UNOBSERVED = ("--quiet", "--no-record", "--no-view")


class Tracked(RunUnderTest):
    """A run under test that remembers every process the launcher started, and theirs."""

    def __init__(self, run_dir: Path, overrides: tuple[str, ...], options: tuple[str, ...] = UNOBSERVED):
        self.processes: set[int] = set()
        super().__init__(run_dir, overrides, options=options)

    def collect(self) -> None:
        super().collect()
        if self.launcher.poll() is None:
            self.processes |= descendants(self.launcher.pid)

    def interrupted_exit(self) -> tuple[int, str]:
        """Wait for the launcher to exit: (its exit status, what it printed)."""
        try:
            code = self.launcher.wait(timeout=WAIT_SECONDS)
        except subprocess.TimeoutExpired:
            pytest.fail(f"the launcher did not exit:\n{self.output()[-3000:]}")
        return code, self.output()

    def survivors(self) -> list[int]:
        """Processes of the run still there: any the launcher was seen to start, or marked as its."""
        return sorted(pid for pid in self.processes | set(processes_started_by(self.launcher.pid)) if running(pid))


def descendants(pid: int) -> set[int]:
    found, pending = set(), [pid]
    while pending:
        children = child_processes(pending.pop())
        found.update(children)
        pending += children
    return found


def running(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[-1].split()[0]
    except OSError:
        return False
    return state != "Z"


def eventually_none_left(run: Tracked, timeout: float = WAIT_SECONDS) -> list[int]:
    """The run's surviving processes once none is left, or when `timeout` has passed."""
    deadline = time.monotonic() + timeout
    while run.survivors() and time.monotonic() < deadline:
        time.sleep(POLL_SECONDS)
    return run.survivors()


def training(run: Tracked) -> None:
    run.wait_for(lambda: run.learner_version() >= 1 and run.run_dir.learner_checkpoint.exists(), "training")
    run.wait_for(lambda: len(run.processes) >= 4, "the services' processes")  # embedder, learner, actor-0, evaluator


def checkpointed_version(run: Tracked) -> int:
    return int(load_checkpoint_state(run.run_dir.learner_checkpoint, torch.device("cpu"))["version"])


@pytest.fixture()
def tracked_runs():
    runs: list[Tracked] = []
    yield runs
    for run in runs:
        run.close()
        for pid in run.survivors():
            os.kill(pid, signal.SIGKILL)


def test_one_interrupt_stops_every_service_and_says_what_it_waits_for(tmp_path, tracked_runs):
    run = Tracked(tmp_path / "run", TRAINING_OVERRIDES)
    tracked_runs.append(run)
    training(run)
    embeddings = run.run_dir.embeddings.read_bytes()
    os.killpg(run.launcher.pid, signal.SIGINT)  # a terminal's Ctrl-C
    code, output = run.interrupted_exit()
    assert code == 130, output
    assert re.search(r"stopping: waiting up to \d+ s for .*learner.* to exit", output), output
    assert "interrupted; every service was stopped" in output
    assert eventually_none_left(run, timeout=0) == []
    assert checkpointed_version(run) >= 1 and run.run_dir.embeddings.read_bytes() == embeddings


def test_a_second_interrupt_during_the_stop_kills_every_service_at_once(tmp_path, tracked_runs):
    run = Tracked(tmp_path / "run", TRAINING_OVERRIDES)
    tracked_runs.append(run)
    training(run)
    os.kill(run.pid("actor", "actor-0"), signal.SIGSTOP)  # an actor that cannot exit by itself
    os.kill(run.launcher.pid, signal.SIGTERM)
    run.wait_for(lambda: "stopping: waiting" in run.output(), "the stop")
    os.kill(run.launcher.pid, signal.SIGINT)
    code, output = run.interrupted_exit()
    assert code == 130, output
    assert "did not exit within" not in output, "the launcher waited out the grace for the hung actor instead of killing it"
    assert re.search(r"SIGINT during the stop: killed .*actor-0", output), output
    assert eventually_none_left(run, timeout=0) == []
    assert checkpointed_version(run) >= 1


def test_sigterm_to_the_process_group_stops_the_embedder_mid_training_and_its_work_is_kept(tmp_path, tracked_runs):
    overrides = ("actor.actors=1", "embedding.epochs=100000", "embedding.checkpoint_every=1", "embedding.torch_threads=1")
    run = Tracked(tmp_path / "run", overrides, options=("--no-record", "--no-view"))  # not quiet: the embedder's progress is printed
    tracked_runs.append(run)
    run.wait_for(lambda: "embedder: hvae epochs 0/100000" in run.output() and run.run_dir.embedder_checkpoint.exists(), "the embedder's first epoch")
    assert "embedder: trajectory dataset" in run.output()
    os.killpg(run.launcher.pid, signal.SIGTERM)  # what `timeout` does
    code, output = run.interrupted_exit()
    assert code == 130, output
    assert eventually_none_left(run, timeout=0) == []
    assert "stopped during" in run.run_dir.log("embedder").read_text()
    assert torch.load(run.run_dir.embedder_checkpoint, weights_only=True)["epoch"] >= 1
    assert dataset_exists(run.run_dir.datasets("gridworld"))


def test_a_killed_launchers_services_end_and_a_relaunch_resumes_its_run(tmp_path, tracked_runs):
    first = Tracked(tmp_path / "run", TRAINING_OVERRIDES)
    tracked_runs.append(first)
    training(first)
    hung = first.pid("actor", "actor-0")
    os.kill(hung, signal.SIGSTOP)  # deaf to the SIGTERM its launcher's death sends: the relaunch must end it
    os.kill(first.launcher.pid, signal.SIGKILL)
    first.launcher.wait()
    version = checkpointed_version(first)
    second = Tracked(tmp_path / "run", TRAINING_OVERRIDES)
    tracked_runs.append(second)
    second.wait_for(lambda: "was killed; waiting up to" in second.output(), "the relaunch's notice of the killed launcher")
    second.wait_for(lambda: not first.survivors(), "the end of the killed launcher's services")
    assert f"process {hung} of the killed launcher did not exit; killing it" in second.output()
    second.wait_for(lambda: re.search(r"resumed from .* at version (\d+)", first.run_dir.log("learner").read_text()), "the learner's resume")
    resumed = int(re.findall(r"resumed from .* at version (\d+)", first.run_dir.log("learner").read_text())[-1])
    assert resumed >= version >= 1
    os.killpg(second.launcher.pid, signal.SIGINT)
    code, output = second.interrupted_exit()
    assert code == 130, output
    assert eventually_none_left(second, timeout=0) == [] and first.survivors() == []
