"""The `actgen` command as a user runs it (real subprocesses): it works, and bad input is one clear line."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from actgen.config import load_config
from actgen.datasets import CACHE_VARIABLE, ActionDataset
from actgen.runs import RunDir

SMALL = ["--set", "gridworld.dataset.trajectories_per_action=16"]
USER_ERROR_EXIT = 2


ROOT = Path(__file__).resolve().parents[1]


def actgen(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    """The `actgen` command of this checkout, run in `cwd`."""
    return subprocess.run([sys.executable, "-m", "actgen.cli", *args], cwd=cwd, capture_output=True, text=True, timeout=120,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})


def assert_one_line_error(result: subprocess.CompletedProcess, *fragments: str) -> None:
    lines = result.stderr.splitlines()
    assert result.returncode == USER_ERROR_EXIT, result.stderr
    assert len(lines) == 1 and lines[0].startswith("actgen: error: "), result.stderr
    for fragment in fragments:
        assert fragment in lines[0]


def test_datasets_command_writes_the_config_and_a_complete_dataset(tmp_path):
    run = RunDir(tmp_path / "run")
    result = actgen("datasets", "--env", "gridworld", "--preset", "smoke", "--run", str(run), "--seed", "4", *SMALL, cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert "datasets ready" in result.stdout
    assert "chunk" in result.stderr  # the progress bar
    saved = json.loads(run.config.read_text())
    assert (saved["env"], saved["preset"], saved["seed"]) == ("gridworld", "smoke", 4)
    assert saved["gridworld"]["dataset"]["trajectories_per_action"] == 16
    dataset = ActionDataset(run.datasets("gridworld"))
    assert dataset.manifest.seed == 4 and dataset.samples(0).shape == (16, 6, 2)
    # a second run finds everything done and changes nothing
    before = {path.name: path.read_bytes() for path in run.datasets("gridworld").iterdir()}
    again = actgen("datasets", "--env", "gridworld", "--preset", "smoke", "--run", str(run), "--seed", "4", "--quiet", *SMALL, cwd=tmp_path)
    assert again.returncode == 0 and again.stderr == ""
    assert {path.name: path.read_bytes() for path in run.datasets("gridworld").iterdir()} == before


@pytest.mark.parametrize(
    "args, fragments",
    [
        (["--env", "atari", "--preset", "smoke"], ["unknown env 'atari'"]),
        (["--env", "gridworld", "--preset", "gigantic"], ["unknown preset 'gigantic'", "local, paper, smoke"]),
        (["--env", "gridworld", "--preset", "smoke", "--set", "ppo.lr=quick"], ["ppo.lr"]),
    ],
    ids=["unknown-env", "unknown-preset", "bad-override"],
)
def test_bad_input_is_one_line_and_exit_code_2(tmp_path, args, fragments):
    result = actgen("datasets", *args, "--run", str(tmp_path / "run"), cwd=tmp_path)
    assert_one_line_error(result, *fragments)
    assert not (tmp_path / "run").exists()


def test_unwritable_run_directory(tmp_path):
    in_the_way = tmp_path / "a-file"
    in_the_way.write_text("not a directory")
    result = actgen("datasets", "--env", "gridworld", "--preset", "smoke", "--run", str(in_the_way / "run"), *SMALL, cwd=tmp_path)
    assert_one_line_error(result, "cannot write to directory", str(in_the_way / "run"))


def control(command: str, run: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "services.control", command, "--run", str(run)], capture_output=True, text=True, timeout=60)


def test_control_without_a_running_launcher_is_one_line(tmp_path):
    assert_one_line_error(control("finish", tmp_path), "no launcher is running", str(tmp_path))
    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True).stdout.strip()
    RunDir(tmp_path).launcher.write_text(json.dumps({"endpoint": "tcp/127.0.0.1:9", "run_id": "r", "pid": int(gone)}))
    assert_one_line_error(control("stop", tmp_path), "no launcher is running", f"process {gone}", "killed")


def test_corrupt_dataset_file(tmp_path, monkeypatch):
    monkeypatch.setenv(CACHE_VARIABLE, str(tmp_path / "cache"))
    run = RunDir(tmp_path / "run")
    command = ["datasets", "--env", "gridworld", "--preset", "smoke", "--run", str(run), "--quiet", *SMALL]
    assert actgen(*command, cwd=tmp_path).returncode == 0
    chunk = (run.datasets("gridworld") / "chunk-00004.npy").resolve()  # in the cache: the file to delete
    chunk.write_bytes(chunk.read_bytes()[:100])
    assert_one_line_error(actgen(*command, cwd=tmp_path), "corrupt dataset file", str(chunk))
    chunk.unlink()
    assert actgen(*command, cwd=tmp_path).returncode == 0
    assert ActionDataset(run.datasets("gridworld")).samples(4 * 64).shape == (16, 6, 2)


def test_changed_settings_on_an_existing_run_are_refused(tmp_path):
    run = tmp_path / "run"
    assert actgen("datasets", "--env", "gridworld", "--preset", "smoke", "--run", str(run), "--quiet", *SMALL, cwd=tmp_path).returncode == 0
    other = ["--set", "gridworld.dataset.trajectories_per_action=8"]
    result = actgen("datasets", "--env", "gridworld", "--preset", "smoke", "--run", str(run), "--quiet", *other, cwd=tmp_path)
    assert_one_line_error(result, "other settings")


def test_a_command_with_other_settings_leaves_the_saved_config_alone_until_restart(tmp_path):
    run = RunDir(tmp_path / "run")
    smoke = ["datasets", "--env", "gridworld", "--run", "run", "--quiet", *SMALL]
    first = actgen(*smoke, "--preset", "smoke", cwd=tmp_path)
    assert first.returncode == 0, first.stderr
    assert f"saved in {run.config}" in first.stdout and "gridworld / smoke / seed 1" in first.stdout
    saved = run.config.read_bytes()
    refused = actgen(*smoke, "--preset", "local", cwd=tmp_path)
    assert_one_line_error(refused, "holds a run with other settings", 'preset: "smoke" -> "local"', "--restart")
    assert run.config.read_bytes() == saved
    restarted = actgen(*smoke, "--preset", "local", "--restart", cwd=tmp_path)
    assert restarted.returncode == 0, restarted.stderr
    assert json.loads(run.config.read_text())["preset"] == "local"


@pytest.mark.parametrize("damage", [lambda data: b"", lambda data: data[: len(data) // 2]], ids=["empty", "truncated"])
def test_a_damaged_embeddings_file_is_one_line_saying_what_to_do(tmp_path, damage):
    run = RunDir(tmp_path / "run").prepare(load_config("gridworld", "smoke"))
    np.savez(run.embeddings, vectors=np.zeros((1024, 16), np.float32))
    run.embeddings.write_bytes(damage(run.embeddings.read_bytes()))
    result = actgen("eval", "--run", str(run), cwd=tmp_path)
    assert_one_line_error(result, f"damaged embeddings file {run.embeddings}", "delete it and run `actgen embed`")


def test_eval_refuses_zero_episodes_before_loading_anything(tmp_path):
    result = actgen("eval", "--run", str(tmp_path), "--episodes", "0", cwd=tmp_path)
    assert result.returncode == USER_ERROR_EXIT and "--episodes: must be at least 1, not 0" in result.stderr


def test_help_says_how_to_train_first():
    result = actgen("--help", cwd=ROOT)
    description = result.stdout.split("options:")[0]
    assert result.returncode == 0 and "To train (the main job): deploy/local.sh" in description
