"""How well embeddings describe what actions do, measured on actions the embedder never saw."""

from __future__ import annotations

import numpy as np
from sklearn.linear_model import LinearRegression
from sklearn.metrics import r2_score


def linear_probe_r2(vectors: np.ndarray, targets: np.ndarray, fit_ids: np.ndarray, score_ids: np.ndarray) -> float:
    """R² on `score_ids` of a linear map from embeddings to `targets`, fitted on `fit_ids`
    (averaged uniformly over the target's columns). A column constant over `score_ids` has no
    R² (nothing to explain) and is left out; it is an error if every column is."""
    targets = targets.reshape(len(targets), -1)
    varying = varies(targets, score_ids)
    if not varying.any():
        raise ValueError("every target column is constant over the scored actions")
    targets = targets[:, varying]
    probe = LinearRegression().fit(vectors[fit_ids], targets[fit_ids])
    return float(r2_score(targets[score_ids], probe.predict(vectors[score_ids])))


def varies(targets: np.ndarray, ids: np.ndarray) -> np.ndarray:
    """Per column of `targets` [A, k], whether it takes more than one value over `ids`."""
    return targets[ids].std(axis=0) > 0


def nearest_neighbour_agreement(vectors: np.ndarray, keys: np.ndarray, reference_ids: np.ndarray, query_ids: np.ndarray) -> float:
    """The fraction of query actions whose nearest reference action (L2 in embedding space) has
    the same key (a row of `keys`, such as the total displacement). Distances are found without a
    [queries, references, d] array (|r|^2 - 2 q.r ranks the references as |q - r|^2 does)."""
    queries = vectors[query_ids].astype(np.float64)
    references = vectors[reference_ids].astype(np.float64)
    distances = (references**2).sum(axis=1)[None, :] - 2.0 * queries @ references.T
    nearest = reference_ids[distances.argmin(axis=1)]
    return float((keys[query_ids] == keys[nearest]).all(axis=1).mean())


def parameter_and_type_quality(vectors: np.ndarray, parameters: dict[str, np.ndarray], types: np.ndarray, fit_ids: np.ndarray,
                               score_ids: np.ndarray) -> dict[str, float]:
    """`probe_r2_<name>_test` for each named array of ground-truth parameters ([A] or [A, k]), a
    linear probe fitted on `fit_ids` and scored on `score_ids` (a parameter constant over
    `score_ids` has no figure), and `nn_same_type_test`: the fraction of `score_ids` whose
    nearest action of `fit_ids` has the same type (int [A])."""
    figures = {
        f"probe_r2_{name}_test": linear_probe_r2(vectors, values, fit_ids, score_ids)
        for name, values in parameters.items()
        if varies(values.reshape(len(values), -1), score_ids).any()
    }
    figures["nn_same_type_test"] = nearest_neighbour_agreement(vectors, types.reshape(-1, 1), fit_ids, score_ids)
    return figures
