"""The documented command that writes example pictures (scripts/stacking_render_examples.py)."""

from __future__ import annotations

import runpy
from pathlib import Path

from PIL import Image

main = runpy.run_path(str(Path(__file__).resolve().parents[2] / "scripts" / "stacking_render_examples.py"))["main"]


def test_render_examples_writes_the_three_pictures(tmp_path):
    assert main(["--out", str(tmp_path), "--size", "64", "--views", "3"]) == 0
    with Image.open(tmp_path / "episode.png") as episode:
        assert episode.width == 4 * 64 and episode.height % 64 == 0
    with Image.open(tmp_path / "observation.png") as observation:
        assert observation.size == (4 * 84 * 3, 84 * 3)
    with Image.open(tmp_path / "dataset-views.png") as views:
        assert views.size == (3 * 84, 16 * 84)
