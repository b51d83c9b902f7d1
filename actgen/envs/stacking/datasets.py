"""Stacking action datasets: pictures of each shape alone, from random viewpoints (reference §6.4).

One sample is one RGB image, uint8 [3, H, W]: the shape alone at the origin with nothing else in
the scene, seen by a camera on a circle of radius 2 m around it, at a height uniform in
[0.5, 2.0] m and an azimuth uniform in [0, 2 pi), looking at the shape's centre. Each shape's
views come from its own seeded stream, so different shapes get different views (the original
seeded every shape alike, so all shapes shared one sequence of 32 distinct viewpoints).
"""

from __future__ import annotations

from functools import partial
from pathlib import Path

import mujoco
import numpy as np

from actgen.datasets import ActionDataset, DatasetCache, Manifest, action_rng, generate
from actgen.envs.stacking.config import StackingDatasetConfig
from actgen.envs.stacking.mjcf import single_shape_xml
from actgen.envs.stacking.rendering import SceneRenderer, orbit_camera
from actgen.envs.stacking.shapes import NUM_SHAPES, shape

CAMERA_RADIUS = 2.0
CAMERA_HEIGHT_RANGE = (0.5, 2.0)
"""The viewpoints of the original `BlockPlayImg` (metres)."""


def manifest(config: StackingDatasetConfig, seed: int) -> Manifest:
    return Manifest(
        env="stacking",
        kind="image",
        num_actions=NUM_SHAPES,
        samples_per_action=config.views_per_shape,
        sample_shape=(3, config.image_size, config.image_size),
        dtype="uint8",
        seed=seed,
        chunk_actions=config.chunk_actions,
        settings={"camera_radius": CAMERA_RADIUS, "camera_heights": list(CAMERA_HEIGHT_RANGE)},
    )


def shape_views(shape_ids: np.ndarray, image_size: int, views: int, seed: int) -> np.ndarray:
    """`views` pictures of each shape: uint8 [len(shape_ids), views, 3, image_size, image_size]."""
    images = np.empty((len(shape_ids), views, 3, image_size, image_size), dtype=np.uint8)
    renderer = SceneRenderer(image_size, image_size)
    try:
        for row, shape_id in enumerate(shape_ids):
            model = mujoco.MjModel.from_xml_string(single_shape_xml(shape(shape_id), image_size))
            data = mujoco.MjData(model)
            mujoco.mj_forward(model, data)
            renderer.use_model(model)
            rng = action_rng(seed, shape_id)
            heights = rng.uniform(*CAMERA_HEIGHT_RANGE, views)
            angles = rng.uniform(0.0, 2 * np.pi, views)
            centre = data.xipos[1].copy()
            for column, (height, angle) in enumerate(zip(heights, angles)):
                image = renderer.render(data, orbit_camera(centre, CAMERA_RADIUS, height, angle))
                images[row, column] = image.transpose(2, 0, 1)
    finally:
        renderer.close()
    return images


def check_rendering(image_size: int) -> None:
    """Render one view here, so that a machine that cannot render fails once, in this process.

    Otherwise each spawned dataset worker fails on its own, printing over the one clear error.
    """
    shape_views(np.zeros(1, dtype=np.int64), image_size, views=1, seed=0)


def generate_datasets(config: StackingDatasetConfig, seed: int, directory: Path, progress: bool = True, cache: DatasetCache | None = None) -> ActionDataset:
    check_rendering(config.image_size)
    chunk = partial(shape_views, image_size=config.image_size, views=config.views_per_shape, seed=seed)
    return generate(directory, manifest(config, seed), chunk, workers=config.workers, progress=progress, cache=cache)
