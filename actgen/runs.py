"""The run directory: where everything a run produces lives (`runs/<run_id>/`)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import torch
from safetensors import safe_open

from actgen.config import RunConfig
from actgen.errors import UserError
from actgen.fileio import atomic_write_bytes, ensure_writable_dir
from actgen.ppo.learner import load_checkpoint_state

CONFIG_FILE = "config.json"
LAUNCHER_FILE = "launcher.json"
"""Where a running launcher says how to reach its bus (removed when it ends)."""


def prepare_run_dir(run_dir: str | Path, config: RunConfig) -> Path:
    """Create the run directory (checking it is writable) and save the resolved config in it."""
    directory = ensure_writable_dir(run_dir)
    atomic_write_bytes(directory / CONFIG_FILE, config.to_json().encode() + b"\n")
    return directory


def run_id_of(run_dir: str | Path) -> str:
    """The bus name of a run: its directory's name, with anything but ASCII letters, digits, '_',
    '.' and '-' replaced by '_'."""
    name = Path(run_dir).resolve().name
    return "".join(c if (c.isascii() and c.isalnum()) or c in "_.-" else "_" for c in name) or "run"


def write_launcher_address(run_dir: str | Path, endpoint: str, run_id: str) -> None:
    atomic_write_bytes(Path(run_dir) / LAUNCHER_FILE, json.dumps({"endpoint": endpoint, "run_id": run_id, "pid": os.getpid()}).encode() + b"\n")


def read_launcher_address(run_dir: str | Path) -> tuple[str, str]:
    """(endpoint, run id) of the launcher running `run_dir` on this machine; a UserError when none is."""
    path = Path(run_dir) / LAUNCHER_FILE
    try:
        address = json.loads(path.read_text())
        endpoint, run_id, pid = str(address["endpoint"]), str(address["run_id"]), int(address["pid"])
    except FileNotFoundError:
        raise UserError(f"no launcher is running {run_dir} (no {path})") from None
    except (OSError, ValueError, KeyError, TypeError) as error:
        raise UserError(f"cannot read {path}: {error}") from None
    if not _process_exists(pid):
        raise UserError(f"no launcher is running {run_dir}: process {pid} of {path} is gone (the launcher was killed)")
    return endpoint, run_id


def _process_exists(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # it exists, as another user's process
        pass
    return True


BEST_WEIGHTS = Path("checkpoints") / "best.safetensors"
LEARNER_CHECKPOINT = Path("checkpoints") / "learner.pt"


def load_policy_weights(run_dir: str | Path, which: str) -> tuple[int, dict[str, np.ndarray]]:
    """(version, tensors) of a run's policy: the best validated ("best") or the learner's latest."""
    run_dir = Path(run_dir)
    if which == "best":
        path = run_dir / BEST_WEIGHTS
        try:
            with safe_open(path, framework="numpy") as weights:
                return int(weights.metadata()["version"]), {name: weights.get_tensor(name) for name in weights.keys()}
        except FileNotFoundError:
            raise UserError(f"no best weights at {path}: has the run validated a version yet?") from None
        except Exception as error:  # safetensors raises its own types for a damaged file
            raise UserError(f"corrupt weights file {path}: {error}") from None
    state = load_checkpoint_state(run_dir / LEARNER_CHECKPOINT, torch.device("cpu"))
    return int(state["version"]), {name: tensor.numpy() for name, tensor in state["policy"].items()}
