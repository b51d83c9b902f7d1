"""The on-disk format of action datasets: seeded, chunked and resumable.

A dataset lives in one directory:

    manifest.json        what the dataset is (see `Manifest`): format version, env, sample
                         shape and dtype, samples per action, seed and the generator's settings
    chunk-00000.npy      samples of actions [0, chunk_actions), shape
    chunk-00001.npy      [actions_in_chunk, samples_per_action, *sample_shape], dtype as declared
    ...

Each chunk is written to a temporary name and renamed, so a chunk file is either complete or
absent; an interrupted generation resumes by computing only the missing chunks. Every action's
samples come from its own random stream, `numpy.random.default_rng([seed, action_id])`, so the
data do not depend on the chunk size or on how many workers produced them.

A run's dataset directory is usually a link into the dataset cache (`DatasetCache`), so that runs
that need the same data (another level of CREATE, a rerun) generate it once.
"""

from __future__ import annotations

import hashlib
import json
import multiprocessing
import os
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from functools import partial
from importlib.util import find_spec
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from actgen.errors import UserError
from actgen.fileio import atomic_save_npy, atomic_write_json
from actgen.stages import advance

FORMAT = "actgen-action-dataset"
FORMAT_VERSION = 1

CACHE_VARIABLE = "ACTGEN_DATASET_CACHE"
"""The environment variable naming the dataset cache's directory; "off" keeps each run's datasets in it."""

ChunkFunction = Callable[[np.ndarray], np.ndarray]
"""Maps the action ids of one chunk to their samples, [len(ids), samples_per_action, *sample_shape]."""


@dataclass(frozen=True)
class Manifest:
    env: str
    kind: str
    """What one sample is: "trajectory" (states over time), "video" or "image"."""
    num_actions: int
    samples_per_action: int
    sample_shape: tuple[int, ...]
    dtype: str
    seed: int
    chunk_actions: int
    settings: dict[str, Any] = field(default_factory=dict)
    """The generator's parameters; a dataset is only resumed under the same settings."""
    format: str = FORMAT
    version: int = FORMAT_VERSION

    @property
    def chunks(self) -> int:
        return -(-self.num_actions // self.chunk_actions)

    def chunk_ids(self, chunk: int) -> np.ndarray:
        start = chunk * self.chunk_actions
        return np.arange(start, min(start + self.chunk_actions, self.num_actions), dtype=np.int64)

    def chunk_shape(self, chunk: int) -> tuple[int, ...]:
        return (len(self.chunk_ids(chunk)), self.samples_per_action, *self.sample_shape)

    def to_json(self) -> dict[str, Any]:
        return {**asdict(self), "sample_shape": list(self.sample_shape)}

    @classmethod
    def from_json(cls, value: dict[str, Any]) -> Manifest:
        return cls(**{**value, "sample_shape": tuple(value["sample_shape"])})


@dataclass(frozen=True)
class DatasetCache:
    """Generated datasets kept for later runs, each under a key of its manifest and of the source
    code of the package that generated it (a change to an environment's code never reuses data
    made by the old code)."""

    root: Path
    code_digest: str

    def entry(self, manifest: Manifest) -> Path:
        key = json.dumps([manifest.to_json(), self.code_digest], sort_keys=True)
        return self.root / f"{manifest.env}-{manifest.kind}-{hashlib.sha256(key.encode()).hexdigest()[:16]}"


def dataset_cache(generator_package: str) -> DatasetCache | None:
    """The cache for datasets made by `generator_package` (e.g. "actgen.envs.create"): in
    $ACTGEN_DATASET_CACHE, else $XDG_CACHE_HOME/actgen/datasets (~/.cache/actgen/datasets);
    None when $ACTGEN_DATASET_CACHE is "off"."""
    configured = os.environ.get(CACHE_VARIABLE, "")
    if configured == "off":
        return None
    root = Path(configured) if configured else Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "actgen" / "datasets"
    return DatasetCache(root.expanduser(), _source_digest(generator_package))


def _source_digest(package: str) -> str:
    spec = find_spec(package)
    if spec is None or not spec.submodule_search_locations:
        raise ValueError(f"{package} is not a package")
    directory = Path(next(iter(spec.submodule_search_locations)))
    digest = hashlib.sha256()
    for source in sorted(directory.rglob("*.py")):
        digest.update(source.relative_to(directory).as_posix().encode() + b"\0" + source.read_bytes())
    return digest.hexdigest()


def action_rng(seed: int, action_id: int) -> np.random.Generator:
    """The random stream that produces one action's samples."""
    return np.random.default_rng([seed, int(action_id)])


def generate(
    directory: str | Path,
    manifest: Manifest,
    make_chunk: ChunkFunction,
    workers: int = 1,
    progress: bool = True,
    cache: DatasetCache | None = None,
) -> ActionDataset:
    """Write every missing chunk of the dataset in `directory` and return it, opened for reading.
    Progress goes to `actgen.stages` (chunks done), which may stop the work between two chunks.

    With a `cache`, the dataset is generated (or found) in the cache's entry for it and
    `directory` becomes a link to that entry, unless `directory` already holds a dataset of its
    own, which is then completed in place.

    `make_chunk` must be picklable (a module-level function, or a `functools.partial` of one)
    when `workers` > 1: chunks are then computed in that many spawned processes.
    """
    directory = Path(directory)
    if cache is not None and not (directory.is_dir() and not directory.is_symlink()):
        entry = cache.entry(manifest)
        generate(entry, manifest, make_chunk, workers, progress)
        _link(directory, entry)
        return ActionDataset(directory)
    _claim(directory, manifest)
    missing = [chunk for chunk in range(manifest.chunks) if not _chunk_is_complete(directory, manifest, chunk)]
    bar = tqdm(
        total=manifest.chunks,
        initial=manifest.chunks - len(missing),
        desc=f"{manifest.env} {manifest.kind} dataset",
        unit="chunk",
        disable=not progress,
    )
    job = partial(_write_chunk, directory, manifest, make_chunk)
    stage = f"{manifest.kind} dataset"
    done = manifest.chunks - len(missing)

    def chunk_written() -> None:
        nonlocal done
        done += 1
        bar.update()
        advance(stage, done, manifest.chunks)

    advance(stage, done, manifest.chunks)
    with bar:
        if workers > 1 and len(missing) > 1:
            # Leaving the pool's block on a stop terminates its workers.
            with multiprocessing.get_context("spawn").Pool(min(workers, len(missing))) as pool:
                for _ in pool.imap_unordered(job, missing):
                    chunk_written()
        else:
            for chunk in missing:
                job(chunk)
                chunk_written()
    return ActionDataset(directory)


class ActionDataset:
    """A complete dataset on disk, opened read-only (chunks are memory-mapped)."""

    def __init__(self, directory: str | Path):
        self.directory = Path(directory)
        self.manifest = read_manifest(self.directory)
        self._chunks = [self._open_chunk(chunk) for chunk in range(self.manifest.chunks)]

    @property
    def num_actions(self) -> int:
        return self.manifest.num_actions

    def samples(self, action_id: int) -> np.ndarray:
        """All samples of one action, [samples_per_action, *sample_shape]."""
        chunk, offset = divmod(int(action_id), self.manifest.chunk_actions)
        return self._chunks[chunk][offset]

    def gather(self, action_ids: np.ndarray) -> np.ndarray:
        """All samples of several actions, [len(action_ids), samples_per_action, *sample_shape]."""
        return np.stack([self.samples(action_id) for action_id in action_ids])

    def _open_chunk(self, chunk: int) -> np.ndarray:
        path = _chunk_path(self.directory, chunk)
        if not path.exists():
            raise UserError(f"dataset {self.directory} is incomplete: {path.name} is missing (rerun `actgen datasets` to finish it)")
        array = _load_chunk(path)
        _check_chunk(path, array, self.manifest, chunk)
        return array


def read_manifest(directory: str | Path) -> Manifest:
    path = Path(directory) / "manifest.json"
    try:
        value = json.loads(path.read_text())
    except FileNotFoundError:
        raise UserError(f"no action dataset at {directory} (missing manifest.json)") from None
    except (OSError, ValueError) as error:
        raise UserError(f"corrupt dataset manifest {path}: {error}") from None
    if not isinstance(value, dict) or value.get("format") != FORMAT:
        raise UserError(f"{path} is not an actgen action-dataset manifest")
    if value.get("version") != FORMAT_VERSION:
        raise UserError(f"{path} has format version {value.get('version')}; this actgen reads version {FORMAT_VERSION}")
    try:
        return Manifest.from_json(value)
    except (TypeError, KeyError) as error:
        raise UserError(f"corrupt dataset manifest {path}: {error}") from None


def dataset_exists(directory: str | Path) -> bool:
    """Whether `directory` holds a complete dataset (every chunk present)."""
    directory = Path(directory)
    if not (directory / "manifest.json").exists():
        return False
    manifest = read_manifest(directory)
    return all(_chunk_path(directory, chunk).exists() for chunk in range(manifest.chunks))


def _link(directory: Path, entry: Path) -> None:
    directory.parent.mkdir(parents=True, exist_ok=True)
    temporary = directory.with_name(f".{directory.name}.link-{os.getpid()}")
    temporary.unlink(missing_ok=True)
    temporary.symlink_to(entry.resolve(), target_is_directory=True)
    os.replace(temporary, directory)


def _claim(directory: Path, manifest: Manifest) -> None:
    """Write the manifest, or check that the one already there describes the same dataset."""
    if (directory / "manifest.json").exists():
        existing = read_manifest(directory)
        if existing != manifest:
            raise UserError(
                f"{directory} holds a dataset made with other settings; delete it or choose another run directory"
            )
        return
    atomic_write_json(directory / "manifest.json", manifest.to_json())


def _chunk_path(directory: Path, chunk: int) -> Path:
    return directory / f"chunk-{chunk:05d}.npy"


def _chunk_is_complete(directory: Path, manifest: Manifest, chunk: int) -> bool:
    path = _chunk_path(directory, chunk)
    if not path.exists():
        return False
    _check_chunk(path, _load_chunk(path), manifest, chunk)
    return True


def _load_chunk(path: Path) -> np.ndarray:
    try:
        return np.load(path, mmap_mode="r", allow_pickle=False)
    except (OSError, ValueError, EOFError) as error:
        raise UserError(f"corrupt dataset file {path}: {error} (delete it and rerun `actgen datasets` to regenerate it)") from None


def _check_chunk(path: Path, array: np.ndarray, manifest: Manifest, chunk: int) -> None:
    expected = manifest.chunk_shape(chunk)
    if array.shape != expected or array.dtype != np.dtype(manifest.dtype):
        raise UserError(
            f"corrupt dataset file {path}: holds {array.dtype}{list(array.shape)}, expected {manifest.dtype}{list(expected)} "
            "(delete it and rerun `actgen datasets` to regenerate it)"
        )


def _write_chunk(directory: Path, manifest: Manifest, make_chunk: ChunkFunction, chunk: int) -> None:
    samples = np.ascontiguousarray(make_chunk(manifest.chunk_ids(chunk)), dtype=manifest.dtype)
    if samples.shape != manifest.chunk_shape(chunk):
        raise ValueError(f"chunk function returned {samples.shape}, expected {manifest.chunk_shape(chunk)}")
    atomic_save_npy(_chunk_path(directory, chunk), samples)
