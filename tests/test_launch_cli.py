"""deploy/local.sh's command line: its help (complete, and without importing torch), where a
relative --run goes, and the values it refuses before anything starts."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from services.launch.__main__ import CALLER_DIR_VARIABLE, run_directory

ROOT = Path(__file__).resolve().parents[1]


def launch(*args: str, cwd: Path = ROOT, **environment: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "services.launch", *args], cwd=cwd, capture_output=True, text=True, timeout=120,
                          env={**os.environ, "PYTHONPATH": str(ROOT), **environment})


def test_help_gives_defaults_choices_exit_statuses_and_examples_without_importing_torch():
    shown = subprocess.run([sys.executable, "-c", "import sys\nfrom services.launch.__main__ import main\ntry:\n    main(['--help'])\n"
                            "except SystemExit:\n    pass\nprint('torch imported' if 'torch' in sys.modules else 'no torch')"],
                           cwd=ROOT, capture_output=True, text=True, timeout=120).stdout
    assert shown.rstrip().endswith("no torch")
    for fragment in ("(default: gridworld)", "(default: local)", "smoke, local, paper", "recommender:", "--restart",
                     "exit status:", "130  interrupted", "examples:", "deploy/local.sh --preset smoke"):
        assert fragment in shown, fragment


def test_a_relative_run_is_taken_from_where_the_user_typed_it(tmp_path, monkeypatch):
    monkeypatch.setenv(CALLER_DIR_VARIABLE, str(tmp_path))
    assert run_directory(Path("mine"), Path("runs/default")) == tmp_path / "mine"
    assert run_directory(None, Path("runs/default")) == Path.cwd() / "runs" / "default"
    monkeypatch.delenv(CALLER_DIR_VARIABLE)
    monkeypatch.chdir(tmp_path)
    assert run_directory(Path("mine"), Path("runs/default")) == tmp_path / "mine"


@pytest.mark.parametrize("args, message", [
    (["--set", "actor.actors=0"], "actor.actors: Input should be greater than 0 (got 0)"),
    (["--set", "ppo.lr=nan"], "ppo.lr: Input should be a finite number (got nan)"),
    (["--seed", "-5"], "seed: Input should be greater than or equal to 0 (got -5)"),
    (["--actors", "0"], "--actors: must be at least 1, not 0"),
    (["--set", "ppo.lrr=1e-3"], "unknown key ppo.lrr; did you mean ppo.lr?"),
], ids=["no-actors", "nan-lr", "negative-seed", "zero-actors-flag", "misspelt-key"])
def test_impossible_values_are_refused_before_anything_starts(tmp_path, args, message):
    done = launch("--preset", "smoke", "--run", "run", *args, cwd=tmp_path)
    assert done.returncode == 2 and message in done.stderr, done.stderr
    assert not (tmp_path / "run").exists()
