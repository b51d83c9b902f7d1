"""The image action datasets: views of each shape, seeded per shape, through the CLI, resumable."""

from __future__ import annotations

import numpy as np

from actgen.cli import main
from actgen.datasets import ActionDataset
from actgen.envs.stacking.datasets import shape_views
from actgen.envs.stacking.shapes import NUM_SHAPES

from stacking_helpers import shape_at

SIZE = 32


def test_each_view_shows_the_shape_in_the_middle_of_an_empty_background():
    ball = shape_at("sphere", 10)
    views = shape_views(np.array([ball]), SIZE, 6, seed=0)
    assert views.shape == (1, 6, 3, SIZE, SIZE) and views.dtype == np.uint8
    for view in views[0]:
        assert view[:, SIZE // 2, SIZE // 2].max() > 50
        assert view[:, :2, :2].max() == 0 and view[:, -2:, -2:].max() == 0


def test_the_views_of_a_shape_depend_on_the_seed_and_the_shape_not_on_its_chunk():
    cube, arch = shape_at("cube", 5), shape_at("arch", 3)
    alone = shape_views(np.array([cube]), SIZE, 4, seed=1)
    together = shape_views(np.array([arch, cube]), SIZE, 4, seed=1)
    np.testing.assert_array_equal(alone[0], together[1])
    assert not np.array_equal(alone, shape_views(np.array([cube]), SIZE, 4, seed=2))
    # The viewpoints vary: no two views of the cube are the same picture.
    assert len({view.tobytes() for view in alone[0]}) == 4


def test_actgen_datasets_writes_every_shape_and_resumes_a_missing_chunk(tmp_path):
    run = tmp_path / "run"
    assert main(["datasets", "--env", "stacking", "--preset", "smoke", "--run", str(run), "--quiet"]) == 0
    directory = run / "datasets" / "stacking-images"
    dataset = ActionDataset(directory)
    samples = dataset.gather(np.arange(NUM_SHAPES))
    assert samples.shape == (NUM_SHAPES, 4, 3, 16, 16)
    assert (samples.reshape(NUM_SHAPES, -1).max(axis=1) > 0).all(), "every shape is visible in its views"
    first_chunk = directory / "chunk-00000.npy"
    written = first_chunk.read_bytes()
    first_chunk.unlink()
    assert main(["datasets", "--env", "stacking", "--preset", "smoke", "--run", str(run), "--quiet"]) == 0
    assert first_chunk.read_bytes() == written
