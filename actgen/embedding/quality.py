"""How well embeddings describe what actions do, measured on actions the embedder never saw."""

from __future__ import annotations

import numpy as np
from sklearn.linear_model import LinearRegression
from sklearn.metrics import r2_score


def linear_probe_r2(vectors: np.ndarray, targets: np.ndarray, fit_ids: np.ndarray, score_ids: np.ndarray) -> float:
    """R² on `score_ids` of a linear map from embeddings to `targets`, fitted on `fit_ids`
    (averaged uniformly over the target's columns)."""
    probe = LinearRegression().fit(vectors[fit_ids], targets[fit_ids])
    return float(r2_score(targets[score_ids], probe.predict(vectors[score_ids])))


def nearest_neighbour_agreement(vectors: np.ndarray, keys: np.ndarray, reference_ids: np.ndarray, query_ids: np.ndarray) -> float:
    """The fraction of query actions whose nearest reference action (L2 in embedding space) has
    the same key (a row of `keys`, such as the total displacement)."""
    queries = vectors[query_ids]
    references = vectors[reference_ids]
    distances = ((queries[:, None, :] - references[None, :, :]) ** 2).sum(axis=-1)
    nearest = reference_ids[distances.argmin(axis=1)]
    return float((keys[query_ids] == keys[nearest]).all(axis=1).mean())
