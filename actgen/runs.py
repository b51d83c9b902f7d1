"""The run directory: where everything a run produces lives (`runs/<run_id>/`)."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import safetensors.numpy
from safetensors import safe_open

from actgen.config import RunConfig, config_summary, embedding_changes, load_saved_config, setting_changes
from actgen.errors import UserError
from actgen.fileio import atomic_write_bytes, atomic_write_json, ensure_writable_dir


MAX_CHANGES_SHOWN = 8
"""Settings listed when a command is refused because they differ from the run's saved ones."""


class RunDir:
    """One run's directory and the one place that names its files.

    Its paths are those of the README's "What a run writes" table, one property (or method, for
    those that take a name) per entry, so that code reading or writing a run's files takes their
    names from here. It also reads and writes the files that belong to the run rather than to one
    component: the config, the best validated weights, the results and the launcher's address.
    Every write is atomic (`actgen.fileio`). It is a path-like: it can be given wherever a path is
    expected.
    """

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)

    def __fspath__(self) -> str:
        return os.fspath(self.path)

    def __str__(self) -> str:
        return str(self.path)

    def __repr__(self) -> str:
        return f"RunDir({str(self.path)!r})"

    @property
    def run_id(self) -> str:
        """The bus name of the run: the directory's name, with anything but ASCII letters, digits,
        '_', '.' and '-' replaced by '_'."""
        name = self.path.resolve().name
        return "".join(c if (c.isascii() and c.isalnum()) or c in "_.-" else "_" for c in name) or "run"

    @property
    def config(self) -> Path:
        """The resolved config of the run."""
        return self.path / "config.json"

    @property
    def datasets_dir(self) -> Path:
        """Where the action datasets of the run's environment are."""
        return self.path / "datasets"

    def datasets(self, name: str) -> Path:
        """One action dataset: chunked `.npy` files and a `manifest.json`."""
        return self.datasets_dir / name

    @property
    def splits(self) -> Path:
        """Train / validation / test action ids."""
        return self.path / "splits.npz"

    @property
    def embeddings(self) -> Path:
        """The embedding of every action (`actgen.embedding.table`)."""
        return self.path / "embeddings.npz"

    @property
    def embedding_quality(self) -> Path:
        """Linear probes of the embeddings on test actions, cluster sizes, time, memory."""
        return self.path / "embedding_quality.json"

    @property
    def embedder_dir(self) -> Path:
        return self.path / "embedder"

    @property
    def embedder_model(self) -> Path:
        """The trained embedder's weights."""
        return self.embedder_dir / "model.safetensors"

    @property
    def embedder_description(self) -> Path:
        """What the trained embedder was trained with (its settings and their fingerprint)."""
        return self.embedder_dir / "model.json"

    @property
    def embedder_checkpoint(self) -> Path:
        """The embedder's training state, which an interrupted training resumes from."""
        return self.embedder_dir / "checkpoint.pt"

    @property
    def learner_checkpoint(self) -> Path:
        """The learner: policy, optimiser, RNG, version (it resumes from this)."""
        return self.path / "checkpoints" / "learner.pt"

    @property
    def best_weights(self) -> Path:
        """The best validated policy, with its version and validation score."""
        return self.path / "checkpoints" / "best.safetensors"

    @property
    def results(self) -> Path:
        """The final evaluation."""
        return self.path / "results.json"

    @property
    def logs_dir(self) -> Path:
        return self.path / "logs"

    def log(self, label: str) -> Path:
        """The log of one service process (`learner`, `actor-0`, ...)."""
        return self.logs_dir / f"{label}.log"

    @property
    def metrics_dir(self) -> Path:
        return self.path / "metrics"

    def metrics_table(self, label: str) -> Path:
        """The metrics one service instance published, as a CSV table (`learner`, `actor-0`, ...:
        `actgen.record.metrics_table`)."""
        return self.metrics_dir / f"{label}.csv"

    @property
    def episodes_dir(self) -> Path:
        return self.path / "episodes"

    def episodes_table(self, label: str) -> Path:
        """One actor's finished episodes, one row each (`actor-0`, ...: `actgen.record.episode_table`)."""
        return self.episodes_dir / f"{label}.csv"

    @property
    def plots_dir(self) -> Path:
        """The learning curves `actgen plot` draws from the metrics tables."""
        return self.path / "plots"

    def record_dir(self, instance: str = "0") -> Path:
        """Where a recorder writes its MCAP files: `record/`, or `record/<instance>/` for a
        second recorder of the run."""
        record = self.path / "record"
        return record if instance == "0" else record / instance

    @property
    def view(self) -> Path:
        """The live viewer's rerun recording."""
        return self.path / "view.rrd"

    @property
    def launcher(self) -> Path:
        """While a launcher runs: how to reach its bus (removed when it ends)."""
        return self.path / "launcher.json"

    def outputs(self) -> list[Path]:
        """Everything a run writes here (the config included), which a restart removes."""
        return [self.config, self.datasets_dir, self.splits, self.embeddings, self.embedding_quality, self.embedder_dir,
                self.learner_checkpoint.parent, self.results, self.logs_dir, self.record_dir(), self.view]

    def prepare(self, config: RunConfig, restart: bool = False, announce: bool = False) -> RunDir:
        """Create the directory (checking it is writable) and save the resolved config in it.

        A directory that holds a run with other settings (`actgen.config.setting_changes`) is
        refused, with the settings that differ, so that a command never mixes two runs' outputs;
        with `restart`, the old run's outputs are removed first and the run starts over. With
        `announce`, the config is printed in one line, with where it was saved."""
        ensure_writable_dir(self.path)
        if restart:
            self._remove_outputs()
        elif self.config.exists():
            self._check_same_settings(config)
        atomic_write_bytes(self.config, config.to_json().encode() + b"\n")
        if announce:
            print(f"actgen: config {config_summary(config)}\nactgen: saved in {self.config.resolve()}", flush=True)
        return self

    def _check_same_settings(self, config: RunConfig) -> None:
        try:
            changes = setting_changes(self.read_config(), config)
        except UserError as error:
            raise UserError(f"{error}; add --restart to start the run in {self.path} over") from None
        if changes:
            shown = "; ".join(changes[:MAX_CHANGES_SHOWN]) + (f"; and {len(changes) - MAX_CHANGES_SHOWN} more" if len(changes) > MAX_CHANGES_SHOWN else "")
            raise UserError(f"{self.path} holds a run with other settings ({shown}): give the same settings to resume it, "
                            f"another --run for a new run, or --restart to delete this run's outputs and start it over")

    def _remove_outputs(self) -> None:
        try:
            self.read_launcher_address()
        except UserError:
            pass
        else:
            raise UserError(f"a launcher is running {self.path}: stop it before restarting the run")
        for output in self.outputs():
            if output.is_dir() and not output.is_symlink():
                shutil.rmtree(output)
            else:
                output.unlink(missing_ok=True)

    def adopt_embeddings(self, source: str | os.PathLike) -> None:
        """Give this run the finished embeddings of the run in `source`, with the datasets, splits
        and embedder they came from, so that its embedder stage loads them instead of training
        again: to compare policies (baselines, ablations) over the same embeddings. This run's
        config must be saved (`prepare`) and agree with the source's on every setting the
        embeddings depend on (`actgen.config.embedding_changes`). The copied
        `embedding_quality.json` names the source ("adopted_from"). Adopting the same source
        again (a resumed run) does nothing."""
        source = RunDir(source)
        config = self.read_config()
        if not config.embedding.learned:
            raise UserError(f"--embeddings-from reuses a trained embedder; {config.embedding.method} embeddings are made afresh in seconds by every run")
        if not (source.embeddings.exists() and source.embedder_description.exists() and source.embedding_quality.exists()):
            raise UserError(f"{source.path} has no finished embeddings: run its embedder first (actgen embed --run {source.path} ...)")
        changes = embedding_changes(source.read_config(), config)
        if changes:
            raise UserError(f"the embeddings in {source.path} were built with other settings ({'; '.join(changes[:MAX_CHANGES_SHOWN])}): "
                            "give this run the same seed, env and embedding settings")
        if self.embeddings.exists():
            if (self.adopted_embeddings() or {}).get("run") == str(source.path.resolve()):
                return
            raise UserError(f"{self.path} already has its own embeddings: add --restart to replace them with those of {source.path}")
        self._copy_embedding_inputs(source)
        quality = json.loads(source.embedding_quality.read_text())
        atomic_write_json(self.embedding_quality, {**quality, "adopted_from": str(source.path.resolve())})
        # Last: the embedder stage takes a run with embeddings and an embedder description as finished.
        atomic_write_bytes(self.embeddings, source.embeddings.read_bytes())

    def adopted_embeddings(self) -> dict[str, Any] | None:
        """Where this run's embeddings came from if `adopt_embeddings` gave them: the source run
        ("run") and the seconds its embedder stage took ("wall_seconds"); None otherwise."""
        try:
            quality = json.loads(self.embedding_quality.read_text())
        except (OSError, ValueError):
            return None
        if "adopted_from" not in quality:
            return None
        return {"run": quality["adopted_from"], "wall_seconds": quality.get("wall_seconds")}

    def _copy_embedding_inputs(self, source: RunDir) -> None:
        """The source's datasets (links into the dataset cache stay links; files are hard-linked
        where the file system allows), splits and trained embedder (without its training state)."""
        staging = self.path / f".{self.datasets_dir.name}.adopting"
        shutil.rmtree(staging, ignore_errors=True)
        shutil.copytree(source.datasets_dir, staging, symlinks=True, copy_function=_link_or_copy)
        if self.datasets_dir.is_dir() and not self.datasets_dir.is_symlink():
            shutil.rmtree(self.datasets_dir)
        staging.rename(self.datasets_dir)
        atomic_write_bytes(self.splits, source.splits.read_bytes())
        self.embedder_dir.mkdir(exist_ok=True)
        for path in (source.embedder_model, source.embedder_description):
            atomic_write_bytes(self.embedder_dir / path.name, path.read_bytes())

    def read_config(self) -> RunConfig:
        return load_saved_config(self.config)

    def save_best_weights(self, version: int, tensors: dict[str, np.ndarray], score: float) -> None:
        """Keep `tensors` as the best validated policy, with its version and validation score."""
        metadata = {"version": str(version), "score": repr(score)}
        atomic_write_bytes(self.best_weights, safetensors.numpy.save(tensors, metadata=metadata))

    def saved_best(self) -> tuple[float, int, dict[str, np.ndarray]] | None:
        """(validation score, version, tensors) of the best weights saved, None when there are
        none or they carry no score."""
        if not self.best_weights.exists():
            return None
        version, metadata, tensors = self._read_best_weights()
        score = metadata.get("score")
        return None if score is None else (float(score), version, tensors)

    def load_best_weights(self) -> tuple[int, dict[str, np.ndarray]]:
        """(version, tensors) of the best validated policy (the learner's latest: `actgen.ppo.learner.run_policy_weights`)."""
        version, _, tensors = self._read_best_weights()
        return version, tensors

    def _read_best_weights(self) -> tuple[int, dict[str, str], dict[str, np.ndarray]]:
        """(version, metadata, tensors) of the best weights; a UserError when missing or damaged."""
        path = self.best_weights
        try:
            with safe_open(path, framework="numpy") as weights:
                metadata = weights.metadata()
                return int(metadata["version"]), metadata, {name: weights.get_tensor(name) for name in weights.keys()}
        except FileNotFoundError:
            raise UserError(f"no best weights at {path}: has the run validated a version yet?") from None
        except Exception as error:  # safetensors raises its own types for a damaged file
            raise UserError(f"corrupt weights file {path}: {error}") from None

    def write_results(self, results: dict[str, Any]) -> None:
        atomic_write_json(self.results, results)

    def results_stamp(self) -> tuple[int, int] | None:
        """(inode, modification time) of results.json, None while there is none: a new stamp
        means new results (each is written to a new file and renamed over the old one)."""
        try:
            status = self.results.stat()
        except FileNotFoundError:
            return None
        return status.st_ino, status.st_mtime_ns

    def read_results(self) -> dict[str, Any]:
        try:
            return json.loads(self.results.read_text())
        except FileNotFoundError:
            raise UserError(f"no results at {self.results}: the run has not finished its final evaluation") from None
        except (OSError, ValueError) as error:
            raise UserError(f"cannot read {self.results}: {error}") from None

    def write_launcher_address(self, endpoint: str) -> None:
        """Say how to reach this process's bus router, for `deploy/control.sh`."""
        address = {"endpoint": endpoint, "run_id": self.run_id, "pid": os.getpid()}
        atomic_write_bytes(self.launcher, json.dumps(address).encode() + b"\n")

    def remove_launcher_address(self) -> None:
        self.launcher.unlink(missing_ok=True)

    def read_launcher_address(self) -> tuple[str, str]:
        """(endpoint, run id) of the launcher running this directory on this machine; a UserError
        when none is."""
        path = self.launcher
        try:
            address = json.loads(path.read_text())
            endpoint, run_id, pid = str(address["endpoint"]), str(address["run_id"]), int(address["pid"])
        except FileNotFoundError:
            raise UserError(f"no launcher is running {self.path} (no {path})") from None
        except (OSError, ValueError, KeyError, TypeError) as error:
            raise UserError(f"cannot read {path}: {error}") from None
        if not _process_exists(pid):
            raise UserError(f"no launcher is running {self.path}: process {pid} of {path} is gone (the launcher was killed)")
        return endpoint, run_id


def _link_or_copy(source: str, destination: str) -> None:
    try:
        os.link(source, destination)
    except OSError:
        shutil.copy2(source, destination)


def _process_exists(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # it exists, as another user's process
        pass
    return True
