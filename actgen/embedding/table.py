"""The embeddings of every action, as the embedder writes them (`embeddings.npz`) and publishes them.

    ids      int64 [A]      global action ids, 0 .. A-1
    vectors  float32 [A, d] the embedding of each action
    split    int64 [A]      0 train, 1 validation, 2 test, -1 in no split
    cluster  int64 [A]      equal-size k-means cluster of each training action, -1 outside training
    method   str            "hvae", "vae" or "ground_truth"
    model_id str            identifies these vectors (a digest of them), so consumers can tell versions apart
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from actgen.errors import UserError
from actgen.fileio import NPZ_READ_ERRORS, atomic_save_npz, damaged_file
from actgen.splits import OUTSIDE, REBUILD_EMBEDDINGS, TRAIN, Splits

ARRAYS = ("ids", "vectors", "split", "cluster")


@dataclass(frozen=True)
class EmbeddingTable:
    ids: np.ndarray
    vectors: np.ndarray
    split: np.ndarray
    cluster: np.ndarray
    method: str
    model_id: str

    def __post_init__(self) -> None:
        problem = self.problem()
        if problem:
            raise ValueError(problem)

    @classmethod
    def build(cls, vectors: np.ndarray, splits: Splits, cluster_of_train: np.ndarray, method: str) -> EmbeddingTable:
        """A table from every action's vector, the splits, and the cluster of each training action
        (in the order of `splits.train`)."""
        vectors = np.ascontiguousarray(vectors, dtype=np.float32)
        count = len(vectors)
        cluster = np.full(count, OUTSIDE, dtype=np.int64)
        cluster[splits.train] = cluster_of_train
        return cls(
            ids=np.arange(count, dtype=np.int64),
            vectors=vectors,
            split=splits.membership(count),
            cluster=cluster,
            method=method,
            model_id=digest(vectors),
        )

    @property
    def dim(self) -> int:
        return self.vectors.shape[1]

    @property
    def splits(self) -> Splits:
        return Splits.from_membership(self.split)

    def problem(self) -> str | None:
        """What is wrong with this table, or None when it is well formed."""
        count = len(self.ids)
        if self.ids.dtype != np.int64 or not np.array_equal(self.ids, np.arange(count)):
            return "ids must be int64 0 .. A-1"
        if self.vectors.dtype != np.float32 or self.vectors.ndim != 2 or len(self.vectors) != count:
            return "vectors must be float32 [A, d]"
        if not np.isfinite(self.vectors).all():
            return "vectors must be finite"
        if self.split.dtype != np.int64 or self.split.shape != (count,) or not np.isin(self.split, (OUTSIDE, 0, 1, 2)).all():
            return "split must be int64 [A] with values -1, 0, 1, 2"
        if self.cluster.dtype != np.int64 or self.cluster.shape != (count,):
            return "cluster must be int64 [A]"
        in_train = self.split == TRAIN
        if (self.cluster[~in_train] != OUTSIDE).any() or (self.cluster[in_train] < 0).any():
            return "cluster must be >= 0 exactly on the training actions"
        return None

    def to_body(self, env: str) -> dict[str, Any]:
        """The embeddings message (`actgen.bus.schemas.EMBEDDINGS`) of this table, for the actions of `env`."""
        return {"env": env, "method": self.method, "model_id": self.model_id, **{name: getattr(self, name) for name in ARRAYS}}

    @classmethod
    def from_body(cls, body: Mapping[str, Any]) -> EmbeddingTable:
        """The table an embeddings message carries (its `env` names the environment, which the
        receiver knows already: the table does not hold it)."""
        return cls(**{name: body[name] for name in ARRAYS}, method=body["method"], model_id=body["model_id"])

    def save(self, path: str | Path) -> None:
        atomic_save_npz(path, **{name: getattr(self, name) for name in ARRAYS}, method=np.array(self.method), model_id=np.array(self.model_id))

    @classmethod
    def load(cls, path: str | Path) -> EmbeddingTable:
        try:
            with np.load(path, allow_pickle=False) as data:
                values = {name: data[name] for name in ARRAYS}
                values.update(method=str(data["method"]), model_id=str(data["model_id"]))
        except FileNotFoundError:
            raise UserError(f"no embeddings at {path}: run `actgen embed` first") from None
        except NPZ_READ_ERRORS as error:
            raise UserError(damaged_file("embeddings file", path, error, REBUILD_EMBEDDINGS)) from None
        try:
            return cls(**values)
        except ValueError as error:
            raise UserError(damaged_file("embeddings file", path, error, REBUILD_EMBEDDINGS)) from None


def digest(vectors: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(vectors, dtype=np.float32).tobytes()).hexdigest()[:16]
