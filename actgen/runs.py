"""The run directory: where everything a run produces lives (`runs/<run_id>/`)."""

from __future__ import annotations

from pathlib import Path

from actgen.config import RunConfig
from actgen.fileio import atomic_write_bytes, ensure_writable_dir

CONFIG_FILE = "config.json"


def prepare_run_dir(run_dir: str | Path, config: RunConfig) -> Path:
    """Create the run directory (checking it is writable) and save the resolved config in it."""
    directory = ensure_writable_dir(run_dir)
    atomic_write_bytes(directory / CONFIG_FILE, config.to_json().encode() + b"\n")
    return directory


def run_id_of(run_dir: str | Path) -> str:
    """The bus name of a run: its directory's name, with anything but letters, digits, '_', '.'
    and '-' replaced by '_'."""
    name = Path(run_dir).resolve().name
    return "".join(c if c.isalnum() or c in "_.-" else "_" for c in name) or "run"
