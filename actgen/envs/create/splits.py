"""The reference CREATE splits of the tools (`full_clean` by tool type, `gran1` by tool angle)."""

from __future__ import annotations

from importlib import resources
from typing import Literal

import numpy as np

from actgen.envs.create.catalog import NO_OP_ID
from actgen.splits import Splits

VALIDATION_SHUFFLE_SEED = 41
"""The original shuffles each test list with RandomState(41) and takes its first half as validation."""


def create_splits(name: Literal["gran1", "full_clean"], validation_fraction: float = 0.5) -> Splits:
    """The reference split `name`, its test list halved into validation and test as the original did.

    The reference lists hold the no-op (id 2365) in both train and test, since it is in every
    action set; here it stays in train only, so the three splits are disjoint. Otherwise this is
    `actgen.splits.reference_splits`, which rejects the shared id.
    """
    folder = resources.files("actgen.data").joinpath("splits")
    train = np.load(folder.joinpath(f"create_{name}_train.npy").open("rb")).astype(np.int64)
    held_out = np.load(folder.joinpath(f"create_{name}_test.npy").open("rb")).astype(np.int64)
    np.random.RandomState(VALIDATION_SHUFFLE_SEED).shuffle(held_out)
    cut = int(round(validation_fraction * len(held_out)))
    val, test = held_out[:cut], held_out[cut:]
    return Splits(train=train, val=val[val != NO_OP_ID], test=test[test != NO_OP_ID])
