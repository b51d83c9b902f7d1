"""Train / validation / test splits of an environment's actions.

The embedder trains only on the training actions, the policy only ever sees training actions
while it learns, model selection uses the validation actions, and the final score is on test.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from actgen.errors import UserError
from actgen.fileio import NPZ_READ_ERRORS, atomic_save_npz, damaged_file

TRAIN, VAL, TEST = 0, 1, 2
SPLIT_NAMES = ("train", "val", "test")
OUTSIDE = -1
"""Membership of actions in no split (such as CREATE tools that a split leaves out)."""
REBUILD_EMBEDDINGS = "delete it and run `actgen embed` or deploy/local.sh on the run again to rebuild it"
"""What to do about a damaged splits or embeddings file (the embedder writes both)."""


@dataclass(frozen=True)
class Splits:
    train: np.ndarray
    val: np.ndarray
    test: np.ndarray

    def __post_init__(self) -> None:
        joined = np.concatenate([self.train, self.val, self.test])
        if len(np.unique(joined)) != len(joined):
            raise ValueError("an action belongs to more than one split")

    def ids(self, split: str) -> np.ndarray:
        return {"train": self.train, "val": self.val, "test": self.test}[split]

    def membership(self, num_actions: int) -> np.ndarray:
        """int64 [num_actions]: 0 train, 1 validation, 2 test, -1 in no split."""
        membership = np.full(num_actions, OUTSIDE, dtype=np.int64)
        for code, ids in enumerate((self.train, self.val, self.test)):
            membership[ids] = code
        return membership

    @classmethod
    def from_membership(cls, membership: np.ndarray) -> Splits:
        membership = np.asarray(membership)
        return cls(*(np.flatnonzero(membership == code).astype(np.int64) for code in (TRAIN, VAL, TEST)))

    def save(self, path: str | Path) -> None:
        atomic_save_npz(path, train=self.train, val=self.val, test=self.test)

    @classmethod
    def load(cls, path: str | Path) -> Splits:
        try:
            with np.load(path, allow_pickle=False) as data:
                return cls(*(data[name].astype(np.int64) for name in SPLIT_NAMES))
        except FileNotFoundError:
            raise UserError(f"no splits at {path}: run `actgen embed` first") from None
        except NPZ_READ_ERRORS as error:
            raise UserError(damaged_file("splits file", path, error, REBUILD_EMBEDDINGS)) from None


def reference_splits(name: str, validation_fraction: float = 0.5) -> Splits:
    """The paper's split `name` (such as "grid_rnd"), its test half split into validation and test.

    As in the paper's code, the test list is shuffled with RandomState(41) and the first
    `validation_fraction` of it becomes the validation split. Ids the reference lists in both
    train and test (CREATE's no-op, which is in every action set) stay in train only.
    """
    folder = resources.files("actgen.data").joinpath("splits")
    train = np.load(folder.joinpath(f"{name}_train.npy").open("rb")).astype(np.int64)
    held_out = np.load(folder.joinpath(f"{name}_test.npy").open("rb")).astype(np.int64)
    np.random.RandomState(41).shuffle(held_out)
    cut = int(round(validation_fraction * len(held_out)))
    val, test = held_out[:cut], held_out[cut:]
    return Splits(train=train, val=val[~np.isin(val, train)], test=test[~np.isin(test, train)])


def random_splits(num_actions: int, train_fraction: float, val_fraction: float, seed: int) -> Splits:
    """A seeded random split of all actions."""
    order = np.random.default_rng(seed).permutation(num_actions).astype(np.int64)
    train_end = int(round(train_fraction * num_actions))
    val_end = train_end + int(round(val_fraction * num_actions))
    return Splits(train=order[:train_end], val=order[train_end:val_end], test=order[val_end:])
