"""Equal-size k-means over the training actions' embeddings (paper §3.4, Eq. 7)."""

from __future__ import annotations

import warnings

import numpy as np
from k_means_constrained import KMeansConstrained
from sklearn.cluster import KMeans
from sklearn.exceptions import ConvergenceWarning

UNCONSTRAINED_STARTS = 10
"""k-means++ starts of the unconstrained k-means whose best centres the balanced one starts from."""

BALANCED_ITERATIONS = 100
"""At most this many balanced assignments (each a min-cost flow). Started from the unconstrained
centres, real embeddings converge in 2 to 35 (grid world, 5,000 Gaussian vectors); the near-equal
vectors of an untrained embedder trade ties forever and would run all of the library's 300, each of
its 10 starts (a minute for CREATE's 1,098 training tools)."""


def equal_size_clusters(vectors: np.ndarray, clusters: int, seed: int) -> np.ndarray:
    """A cluster label (0 .. clusters-1) per row of `vectors`; cluster sizes differ by at most one."""
    count = len(vectors)
    if not 1 <= clusters <= count:
        raise ValueError(f"cannot make {clusters} clusters of {count} actions")
    vectors = np.asarray(vectors, dtype=np.float64)
    with warnings.catch_warnings():
        # fewer distinct vectors than clusters (an untrained embedder): the balanced step still splits them
        warnings.simplefilter("ignore", ConvergenceWarning)
        unconstrained = KMeans(n_clusters=clusters, n_init=UNCONSTRAINED_STARTS, random_state=seed).fit(vectors)
    balanced = KMeansConstrained(
        n_clusters=clusters,
        size_min=count // clusters,
        size_max=-(-count // clusters),
        init=unconstrained.cluster_centers_,
        n_init=1,
        max_iter=BALANCED_ITERATIONS,
        random_state=seed,
    )
    return balanced.fit_predict(vectors).astype(np.int64)
