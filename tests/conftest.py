"""Fixtures shared by the test files."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from actgen.envs.gridworld.dynamics import RIVER_INDICES, SIZE
from bus_run import shared_run  # noqa: F401  (one distributed run, shared by test_faults.py and test_fuzz.py)


@pytest.fixture(scope="session")
def all_layouts() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every grid-world layout: (vertical, river index, opening) arrays over all 6 rivers x 7 openings."""
    combos = list(itertools.product((True, False), RIVER_INDICES, range(1, SIZE - 1)))
    vertical, river, opening = (np.array(column) for column in zip(*combos))
    return vertical, river, opening
