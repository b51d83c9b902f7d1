"""Pictures of the levels: the PNG command, and frames that show what the scene holds."""

import runpy
from pathlib import Path

import numpy as np
from PIL import Image

from actgen.envs.create.levels import LEVELS, build_scene, load_level
from actgen.envs.create.render import PALETTE, render

main = runpy.run_path(str(Path(__file__).resolve().parents[2] / "scripts" / "create_render_levels.py"))["main"]

TOOL_COLOURS = {PALETTE[key] for key in ("cannon", "bucket", "fixed", "bouncy", "trampoline", "fan", "funnel", "hinge", "belt_left", "belt_right")}


def colours(image: np.ndarray) -> set[tuple[int, int, int]]:
    return {tuple(int(v) for v in pixel) for pixel in image.reshape(-1, 3)}


def test_each_level_is_drawn_with_its_target_goal_and_scenery():
    for name in LEVELS:
        level = load_level(name)
        drawn = colours(render(build_scene(level, np.random.default_rng(0)).world))
        assert {PALETTE["background"], PALETTE["target"], PALETTE["goal"], PALETTE["level"]} <= drawn, name
        assert (PALETTE["marker"] in drawn) == (level.marker is not None), name
        assert (PALETTE["boundary"] in drawn) == any(getattr(item, "color", "") == "boundary" for item in level.scenery), name


def test_the_target_is_drawn_where_it_is():
    scene = build_scene(load_level("push"), np.random.default_rng(0))
    x, y = scene.target.body.position
    frame = render(scene.world, 84)
    assert tuple(frame[int(84 - y), int(x)]) == PALETTE["target"]  # row 0 is the top of the screen


def test_render_levels_writes_a_picture_and_an_episode_of_each_level(tmp_path):
    assert main(["--out", str(tmp_path), "--size", "84"]) == 0
    for name in LEVELS:
        start = np.asarray(Image.open(tmp_path / f"{name}.png"))
        sheet = np.asarray(Image.open(tmp_path / f"{name}-episode.png"))
        assert start.shape == (84, 84, 3)
        assert sheet.shape[0] % 85 == 0 and sheet.shape[1] == 6 * 85
        assert colours(sheet) & TOOL_COLOURS, name  # tools were placed
