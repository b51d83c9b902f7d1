"""Pictures to check shape stacking by eye: an episode's frames and dataset views of a few shapes.

    python scripts/stacking_render_examples.py --out runs/stacking-examples

writes `episode.png` (the scene after reset and after each step of the flat-first policy, left to
right, top to bottom), `observation.png` (the last observation the policy got: its grayscale
frames, oldest first, enlarged) and `dataset-views.png` (one row of action-dataset views per
shape, one shape of each type).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from PIL import Image

from actgen.envs.stacking.datasets import shape_views
from actgen.envs.stacking.env import StackingEnv
from actgen.envs.stacking.policies import FlatFirstPolicy
from actgen.envs.stacking.shapes import TYPE_NAMES, type_ids
from actgen.errors import reports_user_errors
from actgen.fileio import atomic_write, ensure_writable_dir

GRID_COLUMNS = 4
OBSERVATION_ZOOM = 3


def episode_frames(seed: int, size: int) -> tuple[list[np.ndarray], np.ndarray]:
    """RGB renders after reset and after every step of the flat-first policy, and the last observation."""
    env = StackingEnv(render_mode="rgb_array", render_size=size)
    policy = FlatFirstPolicy(env)
    obs, _ = env.reset(seed=seed)
    frames = [env.render()]
    terminated = False
    while not terminated:
        obs, _, terminated, _, _ = env.step(policy(obs))
        frames.append(env.render())
    env.close()
    return frames, obs


def grid(images: list[np.ndarray], columns: int) -> np.ndarray:
    """Equal-sized images tiled row by row; missing tiles are black."""
    rows = -(-len(images) // columns)
    blank = np.zeros_like(images[0])
    tiles = images + [blank] * (rows * columns - len(images))
    return np.concatenate([np.concatenate(tiles[r * columns : (r + 1) * columns], axis=1) for r in range(rows)], axis=0)


def save_png(path: Path, image: np.ndarray) -> None:
    atomic_write(path, lambda stream: Image.fromarray(image).save(stream, format="PNG"))


@reports_user_errors("actgen")
def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python scripts/stacking_render_examples.py", description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, type=Path, help="directory for the PNG files (created if needed)")
    parser.add_argument("--seed", type=int, default=0, help="the episode's seed and the dataset's (default 0)")
    parser.add_argument("--size", type=int, default=256, help="side of the episode renders, pixels (default 256)")
    parser.add_argument("--views", type=int, default=8, help="dataset views per shape (default 8)")
    args = parser.parse_args(argv)
    out = ensure_writable_dir(args.out)
    frames, obs = episode_frames(args.seed, args.size)
    save_png(out / "episode.png", grid(frames, GRID_COLUMNS))
    zoomed = np.concatenate(list(obs), axis=1).repeat(OBSERVATION_ZOOM, axis=0).repeat(OBSERVATION_ZOOM, axis=1)
    save_png(out / "observation.png", zoomed)
    shapes = np.array([type_ids(name)[len(type_ids(name)) // 2] for name in TYPE_NAMES])
    views = shape_views(shapes, image_size=84, views=args.views, seed=args.seed)
    save_png(out / "dataset-views.png", grid([view.transpose(1, 2, 0) for row in views for view in row], args.views))
    print(f"wrote episode.png, observation.png and dataset-views.png to {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
