"""One `deploy/local.sh` run of an env's preset as a child process, for the smoke tests of CREATE
and stacking, and the rollouts its recording holds."""

from __future__ import annotations

import subprocess
from pathlib import Path

from actgen.ppo.rollout import Rollout
from actgen.record.reader import read_messages, recording_files
from actgen.runs import RunDir

ROOT = Path(__file__).resolve().parents[1]
RUN_TIMEOUT_SECONDS = 900
"""A smoke run that has not finished by then is stuck (CREATE's takes about two minutes alone on
2 cores, stacking's one, several when other work shares them)."""


def run_preset(env: str, preset: str, run_dir: Path) -> Path:
    """Run `env`'s `preset` into `run_dir` to its end, failing with every service's log if it fails."""
    done = subprocess.run([str(ROOT / "deploy" / "local.sh"), "--env", env, "--preset", preset, "--run", str(run_dir), "--quiet"],
                          capture_output=True, text=True, timeout=RUN_TIMEOUT_SECONDS)
    logs = "\n".join(f"--- {log.name}\n{log.read_text()[-3000:]}" for log in sorted(RunDir(run_dir).logs_dir.glob("*.log")))
    assert done.returncode == 0, f"the run failed:\n{done.stdout}\n{done.stderr}\n{logs}"
    return run_dir


def recorded_rollouts(run_dir: Path) -> list[Rollout]:
    messages = read_messages(recording_files([RunDir(run_dir).record_dir()]))
    return [Rollout.from_body(message.body()) for message in messages if message.topic.startswith("rollouts/")]
