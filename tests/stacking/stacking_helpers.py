"""Helpers for the stacking tests: a plain module, so that it cannot clash with a conftest.py elsewhere."""

from __future__ import annotations

import numpy as np

from actgen.envs.stacking.shapes import shape, type_ids


def shape_at(type_name: str, scale_index: int) -> int:
    """The id of the unrotated shape of `type_name` at its `scale_index`-th scale (-1: the largest)."""
    ids = type_ids(type_name)
    angles = shape(ids[0]).type.angles
    scales = shape(ids[0]).type.scales
    return int(ids[(scale_index % scales) * angles])


def identity_distance(quaternions: np.ndarray) -> np.ndarray:
    """How far each unit quaternion (w, x, y, z) is from no rotation: 1 - |w|."""
    return 1.0 - np.abs(np.asarray(quaternions)[..., 0])
