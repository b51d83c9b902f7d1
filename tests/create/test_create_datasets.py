"""CREATE action datasets: the probe-ball experiment, and datasets written through the suite and the CLI."""

import math

import numpy as np
import pytest

from actgen.cli import main
from actgen.config import load_config
from actgen.datasets import CACHE_VARIABLE, ActionDataset, read_manifest
from actgen.envs.create import datasets
from actgen.envs.create.catalog import NO_OP_ID, NUM_TOOLS, tool
from actgen.envs.create.world import TIME_STEP
from actgen.envs.suite import get_suite
from actgen.errors import UserError

SUITE = get_suite("create")
RAMP = 12


def samples(tool_id, count, seed=0, video=None):
    rng = np.random.default_rng(seed)
    return [datasets.probe_sample(tool(tool_id), rng, video) for _ in range(count)]


def test_a_sample_is_seven_states_of_tool_and_probe():
    states, frames = samples(RAMP, 1)[0]
    assert states.shape == (datasets.WINDOW, datasets.STATE_FEATURES) and states.dtype == np.float32 and frames is None
    assert np.all(states[:, :2] == states[0, :2])  # the tool stays where it was put
    assert np.all(np.abs(states[0, :2]) <= datasets.TOOL_RANGE)
    _, frames = samples(RAMP, 1, video=48)[0]
    assert frames.shape == (datasets.WINDOW, 48, 48) and frames.dtype == np.uint8


def test_samples_are_reproducible_from_their_seed():
    first = samples(1700, 3, seed=5)
    again = samples(1700, 3, seed=5)
    for (a, _), (b, _) in zip(first, again):
        np.testing.assert_array_equal(a, b)


def test_velocities_are_in_screen_units_per_second():
    # free flight past the no-op: each 10-step move matches the recorded velocities
    for states, _ in samples(NO_OP_ID, 20):
        moved = np.diff(states[:, 2:4], axis=0)
        mean_velocity = (states[:-1, 4:6] + states[1:, 4:6]) / 2
        np.testing.assert_allclose(moved, mean_velocity * datasets.STEPS_PER_SAMPLE * TIME_STEP, atol=1e-3)


@pytest.mark.parametrize("contact, window", [(None, (1, 8)), (0, (0, 7)), (3, (0, 7)), (4, (1, 8)), (5, (2, 9)), (8, (2, 9))])
def test_the_window_is_centred_on_the_first_contact_and_shifted_to_fit(contact, window):
    assert datasets.contact_window(contact) == slice(*window)


def test_a_probe_thrown_at_the_no_op_passes_through_its_position_inside_the_window():
    for states, _ in samples(NO_OP_ID, 50):
        distances = np.hypot(*(states[:, 2:4] - states[:, :2]).T)
        assert distances.min() <= datasets.NO_OP_REACH


def test_most_probes_touch_a_big_tool_on_their_first_throw():
    # throw 0 has speed (1 + d) * 12.5 * U(0.6, 1.4): its first recorded speed tells the throw apart
    throws = []
    for states, _ in samples(404, 50):  # a fixed box of side 14
        start = states[0]
        distance = math.dist(start[:2], start[2:4])
        speed = math.hypot(*start[4:6]) * 42
        throws.append(speed <= datasets.SPEED_SCALE * (1 + distance + 0.3) * datasets.SPEED_JITTER[1])
    assert np.mean(throws) > 0.6


def smoke_config(**overrides):
    sets = [f"create.dataset.{key}={value}" for key, value in overrides.items()]
    return load_config("create", "smoke", sets)


def test_the_suite_writes_a_resumable_state_dataset(tmp_path, monkeypatch):
    monkeypatch.setenv(CACHE_VARIABLE, "off")
    run = smoke_config(trajectories_per_action=1, chunk_actions=600, workers=2)
    SUITE.generate_datasets(run, tmp_path, progress=False)
    dataset = SUITE.dataset(run, tmp_path)
    assert dataset.num_actions == NUM_TOOLS and dataset.manifest.kind == "trajectory"
    assert dataset.samples(0).shape == (1, 7, 6)
    chunk = tmp_path / "datasets" / "create-state" / "chunk-00001.npy"
    before = np.load(chunk)
    chunk.unlink()
    SUITE.generate_datasets(smoke_config(trajectories_per_action=1, chunk_actions=600, workers=1), tmp_path, progress=False)
    np.testing.assert_array_equal(np.load(chunk), before)  # the same data, from one worker instead of two
    other = smoke_config(trajectories_per_action=2, chunk_actions=600)
    with pytest.raises(UserError):
        SUITE.generate_datasets(other, tmp_path, progress=False)


def test_the_levels_share_one_cached_dataset_per_seed(tmp_path, monkeypatch):
    monkeypatch.setenv(CACHE_VARIABLE, str(tmp_path / "cache"))
    data = ["create.dataset.trajectories_per_action=1", "create.dataset.chunk_actions=1200"]
    push, navigate = (load_config("create", "smoke", [*data, f"create.level={level}"]) for level in ("push", "navigate"))
    SUITE.generate_datasets(push, tmp_path / "push", progress=False)
    written = {path.name: path.stat().st_mtime_ns for path in (tmp_path / "cache").rglob("chunk-*.npy")}
    SUITE.generate_datasets(navigate, tmp_path / "navigate", progress=False)
    assert {path.name: path.stat().st_mtime_ns for path in (tmp_path / "cache").rglob("chunk-*.npy")} == written
    assert SUITE.dataset(push, tmp_path / "push").directory.resolve() == SUITE.dataset(navigate, tmp_path / "navigate").directory.resolve()
    other_seed = load_config("create", "smoke", data, seed=2)
    SUITE.generate_datasets(other_seed, tmp_path / "seed-2", progress=False)
    assert len(list((tmp_path / "cache").iterdir())) == 2


def test_the_cli_makes_the_video_dataset_when_the_embedder_wants_video(tmp_path):
    args = ["datasets", "--env", "create", "--preset", "smoke", "--run", str(tmp_path), "--quiet"]
    fields = ["dataset.trajectories_per_action=1", "dataset.video_trajectories_per_action=1", "dataset.chunk_actions=1200", "embedding_input=video"]
    sets = [part for field in fields for part in ("--set", f"create.{field}")]
    assert main(args + sets) == 0
    video = ActionDataset(tmp_path / "datasets" / "create-video")
    assert video.manifest.sample_shape == (7, 1, 48, 48) and video.manifest.dtype == "uint8"
    assert read_manifest(tmp_path / "datasets" / "create-state").kind == "trajectory"
    frames = video.samples(100)[0]
    assert frames.min() < 255 == frames.max()  # white background, something drawn
