"""Equal-size k-means over the training actions' embeddings (paper §3.4, Eq. 7)."""

from __future__ import annotations

import numpy as np
from k_means_constrained import KMeansConstrained


def equal_size_clusters(vectors: np.ndarray, clusters: int, seed: int) -> np.ndarray:
    """A cluster label (0 .. clusters-1) per row of `vectors`; cluster sizes differ by at most one."""
    count = len(vectors)
    if not 1 <= clusters <= count:
        raise ValueError(f"cannot make {clusters} clusters of {count} actions")
    model = KMeansConstrained(
        n_clusters=clusters,
        size_min=count // clusters,
        size_max=-(-count // clusters),
        random_state=seed,
    )
    return model.fit_predict(np.asarray(vectors, dtype=np.float64)).astype(np.int64)
