"""Grid-world action datasets and the on-disk store: seeded, chunked, resumable, checked on load."""

from __future__ import annotations

import json
from functools import partial
from pathlib import Path

import numpy as np
import pytest

from actgen.datasets import ActionDataset, dataset_exists, generate, read_manifest
from actgen.envs.gridworld.config import GridDatasetConfig
from actgen.envs.gridworld.datasets import generate_datasets, manifest, trajectories
from actgen.envs.gridworld.dynamics import DIRECTION_DELTAS, MOVES_PER_ACTION, NUM_ACTIONS, macro_moves
from actgen.envs.gridworld.suite import ground_truth_features
from actgen.errors import UserError

TRAJECTORIES = 16
SEED = 3


def small_config(**changes) -> GridDatasetConfig:
    return GridDatasetConfig(**{"trajectories_per_action": TRAJECTORIES, "chunk_actions": 100, **changes})


def chunk_bytes(directory: Path) -> dict[str, bytes]:
    return {path.name: path.read_bytes() for path in sorted(directory.glob("chunk-*.npy"))}


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """An uninterrupted dataset, generated once: what every other run must reproduce."""
    directory = tmp_path_factory.mktemp("reference")
    generate_datasets(small_config(), SEED, directory, progress=False)
    return directory


def test_dataset_has_the_declared_shape_and_every_chunk(reference):
    dataset = ActionDataset(reference)
    assert dataset.num_actions == NUM_ACTIONS
    assert sorted(chunk_bytes(reference)) == [f"chunk-{k:05d}.npy" for k in range(11)]
    samples = dataset.gather(np.arange(NUM_ACTIONS))
    assert samples.shape == (NUM_ACTIONS, TRAJECTORIES, MOVES_PER_ACTION + 1, 2) and samples.dtype == np.uint8
    assert dataset_exists(reference)


def test_positions_stay_inside_and_each_move_goes_one_cell_or_is_blocked_by_a_wall(reference):
    grid_size = GridDatasetConfig().grid_size
    samples = ActionDataset(reference).gather(np.arange(NUM_ACTIONS)).astype(np.int64)
    assert samples.min() == 1 and samples.max() == grid_size - 2
    steps = np.diff(samples, axis=2)  # [actions, samples, 5, 2]
    intended = DIRECTION_DELTAS[macro_moves(np.arange(NUM_ACTIONS))][:, None]  # [actions, 1, 5, 2]
    moved = (steps == intended).all(axis=-1)
    stayed = (steps == 0).all(axis=-1)
    assert (moved | stayed).all()
    target = samples[:, :, :-1] + intended
    into_wall = ((target < 1) | (target > grid_size - 2)).any(axis=-1)
    np.testing.assert_array_equal(stayed, into_wall)


def test_unblocked_trajectories_end_at_the_ground_truth_displacement(reference):
    samples = ActionDataset(reference).gather(np.arange(NUM_ACTIONS)).astype(np.int64)
    far_from_walls = ((samples[:, :, 0] >= 6) & (samples[:, :, 0] <= 73)).all(axis=-1)
    displacement = samples[:, :, -1] - samples[:, :, 0]
    expected = np.broadcast_to(ground_truth_features()[:, None, :2], displacement.shape)
    np.testing.assert_array_equal(displacement[far_from_walls], expected[far_from_walls])
    assert far_from_walls.mean() > 0.7


def test_starts_are_uniform_over_the_free_cells(reference):
    starts = ActionDataset(reference).gather(np.arange(NUM_ACTIONS))[:, :, 0].astype(np.float64)
    # uniform over 1..78: mean 39.5, standard deviation 22.5; 16384 draws per axis reach both ends
    assert starts.reshape(-1, 2).min(axis=0).tolist() == [1, 1] and starts.reshape(-1, 2).max(axis=0).tolist() == [78, 78]
    assert np.abs(starts.reshape(-1, 2).mean(axis=0) - 39.5).max() < 1.0
    assert np.abs(starts.reshape(-1, 2).std(axis=0) - 22.5).max() < 1.0


def test_same_seed_same_bytes_other_seed_other_data(reference, tmp_path):
    generate_datasets(small_config(), SEED, tmp_path / "again", progress=False)
    assert chunk_bytes(tmp_path / "again") == chunk_bytes(reference)
    generate_datasets(small_config(), SEED + 1, tmp_path / "other", progress=False)
    assert not np.array_equal(ActionDataset(tmp_path / "other").samples(5), ActionDataset(reference).samples(5))


def test_data_do_not_depend_on_chunk_size_or_workers(reference, tmp_path):
    generate_datasets(small_config(workers=2), SEED, tmp_path / "two-workers", progress=False)
    assert chunk_bytes(tmp_path / "two-workers") == chunk_bytes(reference)
    config = GridDatasetConfig(trajectories_per_action=TRAJECTORIES, chunk_actions=64)
    by_64 = generate_datasets(config, SEED, tmp_path / "chunks-of-64", progress=False)
    assert len(chunk_bytes(tmp_path / "chunks-of-64")) == 16
    everything = np.arange(NUM_ACTIONS)
    np.testing.assert_array_equal(by_64.gather(everything), ActionDataset(reference).gather(everything))


def test_resume_recomputes_only_the_missing_chunks(reference, tmp_path):
    directory = tmp_path / "resumed"
    generate_datasets(small_config(), SEED, directory, progress=False)
    for name in ("chunk-00003.npy", "chunk-00010.npy"):
        (directory / name).unlink()
    assert not dataset_exists(directory)
    computed = []

    def counting_chunk(ids: np.ndarray) -> np.ndarray:
        computed.append(int(ids[0]))
        return trajectories(ids, 80, TRAJECTORIES, SEED)

    generate(directory, manifest(small_config(), SEED), counting_chunk, progress=False)
    assert computed == [300, 1000]
    assert chunk_bytes(directory) == chunk_bytes(reference)


def test_interrupted_generation_resumes_to_the_same_dataset(reference, tmp_path):
    directory = tmp_path / "interrupted"
    config = small_config()
    done = []

    def interrupted_after_four(ids: np.ndarray) -> np.ndarray:
        if len(done) == 4:
            raise KeyboardInterrupt
        done.append(ids[0])
        return trajectories(ids, config.grid_size, TRAJECTORIES, SEED)

    with pytest.raises(KeyboardInterrupt):
        generate(directory, manifest(config, SEED), interrupted_after_four, progress=False)
    assert len(chunk_bytes(directory)) == 4 and not dataset_exists(directory)
    assert sorted(path.name for path in directory.iterdir()) == [f"chunk-{k:05d}.npy" for k in range(4)] + ["manifest.json"]
    with pytest.raises(UserError, match="incomplete"):
        ActionDataset(directory)
    generate_datasets(config, SEED, directory, progress=False)
    assert chunk_bytes(directory) == chunk_bytes(reference)


def truncate_to_half(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def write_wrong_shape(path: Path) -> None:
    np.save(path, np.zeros((3, 2), dtype=np.uint8))


def write_garbage(path: Path) -> None:
    path.write_bytes(b"not a numpy file at all")


def write_nothing(path: Path) -> None:
    path.write_bytes(b"")


@pytest.mark.parametrize("damage", [truncate_to_half, write_wrong_shape, write_garbage, write_nothing])
def test_a_damaged_chunk_is_a_user_error_naming_the_file(reference, tmp_path, damage):
    directory = tmp_path / "damaged"
    generate_datasets(small_config(), SEED, directory, progress=False)
    damage(directory / "chunk-00002.npy")
    for attempt in (lambda: ActionDataset(directory), lambda: generate_datasets(small_config(), SEED, directory, progress=False)):
        with pytest.raises(UserError, match="chunk-00002.npy") as error:
            attempt()
        assert "\n" not in str(error.value)


@pytest.mark.parametrize(
    "changes, seed",
    [({}, SEED + 1), ({"trajectories_per_action": 8}, SEED), ({"grid_size": 40}, SEED), ({"chunk_actions": 64}, SEED)],
)
def test_a_dataset_made_with_other_settings_is_not_resumed(reference, tmp_path, changes, seed):
    directory = tmp_path / "existing"
    generate_datasets(small_config(), SEED, directory, progress=False)
    with pytest.raises(UserError, match="other settings"):
        generate_datasets(small_config(**changes), seed, directory, progress=False)
    assert chunk_bytes(directory) == chunk_bytes(reference)


@pytest.mark.parametrize(
    "rewrite",
    [
        lambda manifest: "{ not json",
        lambda manifest: json.dumps({**manifest, "format": "something-else"}),
        lambda manifest: json.dumps({**manifest, "version": 99}),
        lambda manifest: json.dumps({key: value for key, value in manifest.items() if key != "sample_shape"}),
        lambda manifest: json.dumps({**manifest, "unexpected": 1}),
    ],
    ids=["not-json", "other-format", "other-version", "missing-key", "unknown-key"],
)
def test_a_bad_manifest_is_a_user_error(tmp_path, rewrite):
    directory = tmp_path / "bad-manifest"
    generate_datasets(small_config(trajectories_per_action=1), SEED, directory, progress=False)
    path = directory / "manifest.json"
    path.write_text(rewrite(json.loads(path.read_text())))
    with pytest.raises(UserError, match="manifest"):
        read_manifest(directory)


def test_no_dataset_here_is_a_user_error(tmp_path):
    with pytest.raises(UserError, match="no action dataset"):
        ActionDataset(tmp_path)
    assert not dataset_exists(tmp_path)


def test_workers_need_a_picklable_chunk_function_and_get_one_from_the_generator(tmp_path):
    chunk = partial(trajectories, grid_size=80, samples=2, seed=SEED)
    dataset = generate(tmp_path, manifest(GridDatasetConfig(trajectories_per_action=2, chunk_actions=256), SEED), chunk, workers=2, progress=False)
    np.testing.assert_array_equal(dataset.samples(700), trajectories(np.array([700]), 80, 2, SEED)[0])
