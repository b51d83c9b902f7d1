"""The dataset cache: runs that need the same data share one generated copy, and nothing else."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from actgen.config import load_config
from actgen.datasets import CACHE_VARIABLE, ActionDataset, DatasetCache, dataset_cache, generate
from actgen.envs.gridworld.config import GridDatasetConfig
from actgen.envs.gridworld.datasets import manifest, trajectories
from actgen.runs import RunDir

CONFIG = GridDatasetConfig(trajectories_per_action=2, chunk_actions=256)
SEED = 5


class CountingChunks:
    """The grid world's chunk function, counting the chunks it computes."""

    def __init__(self, seed: int = SEED):
        self.seed = seed
        self.computed = 0

    def __call__(self, action_ids: np.ndarray) -> np.ndarray:
        self.computed += 1
        return trajectories(action_ids, CONFIG.grid_size, CONFIG.trajectories_per_action, self.seed)


def make(directory: Path, cache: DatasetCache | None, seed: int = SEED) -> tuple[ActionDataset, CountingChunks]:
    chunks = CountingChunks(seed)
    return generate(directory, manifest(CONFIG, seed), chunks, progress=False, cache=cache), chunks


def test_a_second_run_links_to_the_first_runs_data_and_computes_nothing(tmp_path):
    cache = DatasetCache(tmp_path / "cache", code_digest="code-1")
    first, first_chunks = make(tmp_path / "run-1" / "datasets" / "gridworld", cache)
    second, second_chunks = make(tmp_path / "run-2" / "datasets" / "gridworld", cache)
    assert first_chunks.computed == manifest(CONFIG, SEED).chunks and second_chunks.computed == 0
    entry = cache.entry(manifest(CONFIG, SEED))
    for dataset in (first, second):
        assert dataset.directory.is_symlink() and dataset.directory.resolve() == entry.resolve()
    np.testing.assert_array_equal(second.samples(700), trajectories(np.array([700]), CONFIG.grid_size, 2, SEED)[0])


def test_other_settings_or_other_code_get_their_own_entry(tmp_path):
    cache = DatasetCache(tmp_path / "cache", code_digest="code-1")
    changed_code = DatasetCache(tmp_path / "cache", code_digest="code-2")
    entries = {cache.entry(manifest(CONFIG, SEED)), cache.entry(manifest(CONFIG, SEED + 1)), changed_code.entry(manifest(CONFIG, SEED))}
    assert len(entries) == 3
    make(tmp_path / "run" / "gridworld", cache)
    _, chunks = make(tmp_path / "other-seed" / "gridworld", cache, seed=SEED + 1)
    assert chunks.computed == manifest(CONFIG, SEED).chunks


def test_a_run_directory_with_data_of_its_own_is_completed_in_place(tmp_path):
    directory = tmp_path / "old-run" / "gridworld"
    make(directory, cache=None)
    (directory / "chunk-00001.npy").unlink()
    dataset, chunks = make(directory, DatasetCache(tmp_path / "cache", code_digest="code-1"))
    assert chunks.computed == 1 and not dataset.directory.is_symlink()
    assert not (tmp_path / "cache").exists()


def test_restarting_a_run_removes_its_link_and_keeps_the_cached_data(tmp_path):
    cache = DatasetCache(tmp_path / "cache", code_digest="code-1")
    run_dir = RunDir(tmp_path / "run")
    run_dir.prepare(load_config("gridworld", "smoke", []))
    make(run_dir.datasets("gridworld"), cache)
    run_dir.prepare(load_config("gridworld", "smoke", []), restart=True)
    assert not run_dir.datasets_dir.exists()
    assert ActionDataset(cache.entry(manifest(CONFIG, SEED))).num_actions == manifest(CONFIG, SEED).num_actions


def test_the_cache_directory_comes_from_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv(CACHE_VARIABLE, str(tmp_path / "mine"))
    assert dataset_cache("actgen.envs.gridworld").root == tmp_path / "mine"
    monkeypatch.setenv(CACHE_VARIABLE, "off")
    assert dataset_cache("actgen.envs.gridworld") is None
    monkeypatch.delenv(CACHE_VARIABLE)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert dataset_cache("actgen.envs.gridworld").root == tmp_path / "xdg" / "actgen" / "datasets"


def test_the_code_digest_names_the_generating_package_and_differs_between_packages():
    grid, create = dataset_cache("actgen.envs.gridworld"), dataset_cache("actgen.envs.create")
    assert grid.code_digest == dataset_cache("actgen.envs.gridworld").code_digest
    assert grid.code_digest != create.code_digest
    with pytest.raises(ValueError, match="not a package"):
        dataset_cache("actgen.datasets")


def test_a_link_whose_cache_entry_was_deleted_is_made_again(tmp_path):
    cache = DatasetCache(tmp_path / "cache", code_digest="code-1")
    directory = tmp_path / "run" / "gridworld"
    make(directory, cache)
    shutil.rmtree(cache.root)
    dataset, chunks = make(directory, cache)
    assert chunks.computed == manifest(CONFIG, SEED).chunks and dataset.num_actions == manifest(CONFIG, SEED).num_actions
