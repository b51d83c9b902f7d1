"""Headless drawing of a CREATE world with Pillow: RGB frames, and grayscale ones for observations.

The picture is the world seen the right way round: +x to the right, +y up. (The original's frames
were mirrored left-right, reference §5; nothing here depends on that, and an unmirrored frame
shows the agent's placement coordinates as they are.) Colours are the original's where it drew
plain shapes; mechanisms it drew with sprites get flat colours and a dark mark for their
direction. Grayscale is ITU-R 601 luma of the same colours, as the original's OpenCV conversion.
"""

from __future__ import annotations

import numpy as np
from PIL import Image, ImageDraw

from actgen.envs.create.world import WORLD_SIZE, World

PALETTE: dict[str, tuple[int, int, int]] = {
    "background": (255, 255, 255),
    "target": (244, 91, 105),
    "marker": (121, 173, 220),
    "goal": (124, 253, 46),
    "subgoal": (211, 254, 185),
    "fixed": (250, 133, 53),
    "bouncy": (8, 103, 136),
    "hinge": (250, 145, 73),
    "level": (70, 130, 180),
    "boundary": (176, 196, 222),
    "box": (150, 100, 50),
    "black": (0, 0, 0),
    "trampoline": (46, 139, 87),
    "cannon": (105, 105, 105),
    "fan": (180, 160, 230),
    "belt_right": (120, 80, 160),
    "belt_left": (200, 60, 160),
    "funnel": (218, 165, 32),
    "bucket": (139, 69, 19),
    "mark": (40, 40, 40),
}
"""RGB of every colour name a Drawable may use (the original's values from reference §5 first)."""


def luma(rgb: tuple[int, int, int]) -> int:
    """ITU-R 601-2 luma, as Pillow's and OpenCV's RGB to gray conversions."""
    return int(round(0.299 * rgb[0] + 0.587 * rgb[1] + 0.114 * rgb[2]))


GRAY_PALETTE = {name: luma(rgb) for name, rgb in PALETTE.items()}


def render(world: World, size: int = int(WORLD_SIZE), gray: bool = False) -> np.ndarray:
    """The world drawn on a `size` x `size` canvas: uint8 [size, size, 3], or [size, size] if `gray`."""
    palette = GRAY_PALETTE if gray else PALETTE
    image = Image.new("L" if gray else "RGB", (size, size), palette["background"])
    draw = ImageDraw.Draw(image)
    scale = size / WORLD_SIZE
    for thing in sorted(world.things, key=lambda thing: thing.layer):
        for item in thing.drawables:
            points = [_to_canvas(item.body.local_to_world(point), scale, size) for point in item.points]
            color = palette[item.color]
            if item.kind == "disc":
                (x, y), radius = points[0], item.size * scale
                draw.ellipse((x - radius, y - radius, x + radius, y + radius), fill=color)
            elif item.kind == "line":
                draw.line(points, fill=color, width=max(1, int(round(item.size * scale))))
            else:
                draw.polygon(points, fill=color)
    return np.asarray(image)


def _to_canvas(point, scale: float, size: int) -> tuple[float, float]:
    """World px (y up) to canvas pixels (y down); Pillow's pixel centres sit at integer + 0.5."""
    return point[0] * scale - 0.5, size - point[1] * scale - 0.5
