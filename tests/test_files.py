"""Files (issue 6): written whole or not at all; a learner checkpoint restores everything training
depends on, and a damaged or foreign one is refused with one clear line; an unwritable, read-only
or full run directory gives a one-line error, in a thread of an in-process run as well."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import torch

from actgen.bus import schemas
from actgen.bus.codec import encode
from actgen.cli import main as cli_main
from actgen.config import RunConfig, load_config
from actgen.envs.action_sets import UniformSets
from actgen.envs.gridworld.suite import ground_truth_features
from actgen.envs.suite import get_suite
from actgen.errors import UserError
from actgen.fileio import atomic_write, atomic_write_bytes
from actgen.policy.agent import Agent
from actgen.policy.build import make_policy
from actgen.ppo.learner import PPOLearner, load_checkpoint_state
from actgen.ppo.rollout import RolloutCollector
from actgen.record.writer import RunRecorder
from actgen.runs import RunDir

ROOT = Path(__file__).resolve().parents[1]
STEPS, ENVS = 16, 2


def leftovers(directory: Path) -> list[str]:
    return sorted(path.name for path in directory.iterdir() if path.name.endswith(".tmp"))


def test_a_write_that_fails_leaves_the_old_file_whole_and_no_temporary(tmp_path):
    target = tmp_path / "results.json"
    target.write_bytes(b"old and whole")

    def half_then_fail(stream) -> None:
        stream.write(b"new but ha")
        raise RuntimeError("the writer died")

    with pytest.raises(RuntimeError):
        atomic_write(target, half_then_fail)
    assert target.read_bytes() == b"old and whole" and leftovers(tmp_path) == []


def small_run(hidden_dim: int = 16) -> RunConfig:
    return load_config("gridworld", "smoke", [f"ppo.rollout_steps={STEPS}", f"actor.envs_per_actor={ENVS}", f"policy.hidden_dim={hidden_dim}",
                                              "ppo.minibatches=2", "ppo.epochs=2"])


def learner_and_rollouts(run: RunConfig, count: int) -> tuple[PPOLearner, list]:
    """A grid-world learner, and `count` rollouts collected with its initial policy."""
    embeddings = torch.from_numpy(ground_truth_features())
    env = get_suite("gridworld").make_vector_env(run, ENVS, UniformSets(np.arange(len(embeddings)), run.sampling.set_size))
    spec = get_suite("gridworld").spec(run)
    policy = make_policy(run, spec, embeddings.shape[1])
    agent = Agent(make_policy(run, spec, embeddings.shape[1]), embeddings.numpy(), torch.device("cpu"), seed=3)
    agent.load_weights({name: tensor.numpy() for name, tensor in policy.state_dict().items()})
    collector = RolloutCollector(env, STEPS, "actor-0", seed=4)
    rollouts = [collector.collect(agent.act, 0, "model", "learner-start")[0] for _ in range(count)]
    return PPOLearner(policy, embeddings, run, torch.device("cpu")), rollouts


def trained(learner: PPOLearner, rollout) -> dict[str, torch.Tensor]:
    learner.offer(rollout)
    learner.update()
    return {name: tensor.clone() for name, tensor in learner.policy.state_dict().items()}


def test_a_resumed_learner_continues_exactly_as_the_uninterrupted_one(tmp_path):
    """Version, env steps, optimiser moments, reward scaling and the minibatch RNG all come back:
    the next update after a resume gives the very weights the uninterrupted learner gives."""
    run = small_run()
    learner, rollouts = learner_and_rollouts(run, 2)
    trained(learner, rollouts[0])
    learner.save_checkpoint(tmp_path / "learner.pt")
    uninterrupted = trained(learner, rollouts[1])

    resumed, _ = learner_and_rollouts(run, 0)
    resumed.load_checkpoint(tmp_path / "learner.pt")
    assert (resumed.version, resumed.env_steps) == (1, STEPS * ENVS)
    after_resume = trained(resumed, rollouts[1])
    assert all(torch.equal(after_resume[name], uninterrupted[name]) for name in uninterrupted)


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("checkpoint") / "learner.pt"
    learner, rollouts = learner_and_rollouts(small_run(), 1)
    trained(learner, rollouts[0])
    learner.save_checkpoint(path)
    return path


def refusal(path: Path, run: RunConfig | None = None) -> str:
    with pytest.raises(UserError) as refused:
        if run is None:
            load_checkpoint_state(path, torch.device("cpu"))
        else:
            learner_and_rollouts(run, 0)[0].load_checkpoint(path)
    message = str(refused.value)
    assert "\n" not in message and str(path) in message
    return message


def test_a_truncated_checkpoint_is_refused(checkpoint, tmp_path):
    truncated = tmp_path / "learner.pt"
    truncated.write_bytes(checkpoint.read_bytes()[: checkpoint.stat().st_size // 2])
    assert "corrupt or truncated checkpoint" in refusal(truncated) and "delete it to start over" in refusal(truncated)


def test_a_checkpoint_of_garbage_or_of_something_else_is_refused(tmp_path):
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(np.random.default_rng(0).bytes(4096))
    assert "corrupt or truncated checkpoint" in refusal(garbage)
    other = tmp_path / "other.pt"
    torch.save({"weights": torch.zeros(3)}, other)
    assert "is not an actgen learner checkpoint" in refusal(other)


def test_a_checkpoint_missing_state_is_refused(checkpoint, tmp_path):
    state = torch.load(checkpoint, weights_only=True)
    del state["optimizer"]
    partial = tmp_path / "partial.pt"
    torch.save(state, partial)
    assert "lacks optimizer" in refusal(partial)


def test_a_checkpoint_of_another_policy_is_refused(checkpoint):
    assert "does not fit this run's policy" in refusal(checkpoint, small_run(hidden_dim=32))


def test_a_run_directory_that_cannot_be_made_is_one_clear_error(tmp_path):
    (tmp_path / "a-file").write_text("not a directory")
    with pytest.raises(UserError, match="cannot write to directory .*a-file/run"):
        RunDir(tmp_path / "a-file" / "run").prepare(load_config("gridworld", "smoke"))


@pytest.fixture()
def mounted(tmp_path) -> Iterator[callable]:
    """Mount small tmpfs file systems for a test (root only; skipped where mounting is refused)."""
    mounts: list[Path] = []

    def mount(options: str) -> Path:
        point = tmp_path / f"mount-{len(mounts)}"
        point.mkdir()
        done = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(point)], capture_output=True, text=True)
        if done.returncode != 0:
            pytest.skip(f"cannot mount a tmpfs here: {done.stderr.strip()}")
        mounts.append(point)
        return point

    yield mount
    for point in mounts:
        subprocess.run(["umount", str(point)], capture_output=True)


def test_a_full_disk_is_one_clear_error_and_leaves_nothing_behind(mounted, checkpoint):
    full = mounted("size=64k")
    with pytest.raises(UserError, match="No space left on device"):
        atomic_write_bytes(full / "learner.pt", checkpoint.read_bytes() * 8)
    assert leftovers(full) == [] and not (full / "learner.pt").exists()


def test_a_read_only_run_directory_is_one_clear_error(mounted):
    read_only = mounted("ro,size=64k")
    with pytest.raises(UserError, match="cannot write to directory .*Read-only file system"):
        RunDir(read_only / "run").prepare(load_config("gridworld", "smoke"))


def test_an_in_process_run_on_a_full_disk_stops_with_one_line_not_a_thread_traceback(mounted):
    """The config fits, the embeddings do not: the embedder's thread hits the full disk, and the
    launcher stops every service and prints one line. (No viewer: rerun's own file writer reports a full
    disk on stderr in its own words.)"""
    full = mounted("size=48k")
    done = subprocess.run([sys.executable, "-m", "services.launch", "--preset", "smoke", "--in-process", "--run", str(full / "run"),
                           "--set", "embedding.method=ground_truth", "--no-record", "--no-view"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 2, done.stdout + done.stderr
    assert "Traceback" not in done.stderr and "Exception in thread" not in done.stderr
    assert [line for line in done.stderr.splitlines() if line.startswith("actgen: error:")] == done.stderr.strip().splitlines()[-1:]
    assert "No space left on device" in done.stderr


def test_a_replay_into_a_read_only_directory_is_one_clear_error(mounted, tmp_path, capsys):
    run = load_config("gridworld", "smoke")
    recorder = RunRecorder(RunDir(tmp_path).record_dir(), "unit", run.to_json(), run.record)
    recorder.record("metrics/learner/0", encode(schemas.METRICS, {"service": "learner", "instance": "0", "step": 0, "time": 1.7e9, "values": {"loss": 0.5}}), 1_000)
    recorder.close()
    read_only = mounted("ro,size=64k")
    assert cli_main(["replay", str(RunDir(tmp_path).record_dir()), "--rrd", str(read_only / "replay.rrd"), "--quiet"]) == 2
    assert capsys.readouterr().err.strip() == f"actgen: error: cannot write to directory {read_only}: Read-only file system"
